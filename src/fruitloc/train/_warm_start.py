"""A trainable Ultralytics checkpoint from a shipped ONNX model (``init_weights: X.onnx``).

The shipped models exist only as ONNX (the training checkpoints stay on the machine that made
them), and an ONNX export has every BatchNorm folded into its convolution. To go on training
from one, :func:`checkpoint_from_onnx` copies the folded weights into an unfolded model of the
same architecture and re-creates each BatchNorm so that the network computes exactly what the
ONNX model computes, in eval mode *and* in train mode on typical images:

- conv weight ``W`` and folded bias ``b`` are copied as they are;
- one forward pass over ``calibration`` images records, per channel ``c``, the mean ``m_c``
  and standard deviation ``s_c`` of that convolution's output ``W * x``;
- BN gets ``gamma = s_c``, ``beta = b_c + m_c``, running mean ``m_c``, running variance
  ``s_c^2 - eps``: then ``BN(W * x) = W * x + b`` for the calibration batch's statistics (train
  mode) and for the running ones (eval mode).

With the identity BN instead (gamma 1, beta b) train mode would normalise every layer to unit
variance, which is a different network and throws most of the trained weights away.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from fruitloc.errors import ModelError, expect

#: Images in the calibration pass (more gives steadier statistics, costs memory).
CALIBRATION_IMAGES = 16


def _onnx_tensors(onnx_path: Path) -> dict[str, np.ndarray]:
    import onnx
    from onnx import numpy_helper

    try:
        model = onnx.load(str(onnx_path))
    except Exception as exc:  # noqa: BLE001 - any parse failure is a model error here
        raise ModelError(f"expected an ONNX model at {onnx_path}, got {type(exc).__name__}: "
                         f"{exc}") from None
    return {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}


def _calibration_batch(paths: list[Path], imgsz: int):
    import torch

    images = []
    for p in paths[:CALIBRATION_IMAGES]:
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        expect(img is not None, f"a readable calibration image at {p}", "an unreadable file")
        img = cv2.resize(img, (imgsz, imgsz), interpolation=cv2.INTER_AREA)
        images.append(img[:, :, ::-1].transpose(2, 0, 1) / 255.0)   # RGB, CHW, 0..1 as YOLO
    expect(images, "at least one calibration image", "none")
    return torch.tensor(np.stack(images), dtype=torch.float32)


def checkpoint_from_onnx(onnx_path: str | os.PathLike, out_pt: str | os.PathLike, *,
                         model_yaml: str, class_names: tuple[str, ...],
                         calibration: list[Path], imgsz: int) -> Path:
    """Write ``out_pt``, an Ultralytics checkpoint of ``model_yaml`` (e.g.
    ``yolo11n-seg.yaml``) with ``len(class_names)`` classes carrying the weights of
    ``onnx_path`` (an Ultralytics ONNX export of that architecture), BatchNorm re-created from
    a pass over the ``calibration`` image files at ``imgsz`` (see the module docstring).

    Raises ModelError when a tensor of the architecture is missing from the ONNX file or has
    another shape (a different architecture or class count).
    """
    import torch
    from ultralytics.nn.modules import Conv
    from ultralytics.nn.tasks import SegmentationModel

    tensors = _onnx_tensors(Path(onnx_path))
    model = SegmentationModel(model_yaml, nc=len(class_names), verbose=False)
    model.names = dict(enumerate(class_names))
    convs = {name: m for name, m in model.named_modules() if isinstance(m, Conv)}
    folded = {f"{name}.conv.{k}" for name in convs for k in ("weight", "bias")}
    state = model.state_dict()
    with torch.no_grad():
        for key, param in state.items():
            if ".bn." in key or key.endswith("num_batches_tracked") or key in folded:
                continue
            if key not in tensors and key.startswith("model.") and "dfl" in key:
                continue                                  # DFL: a fixed, untrained conv
            expect(key in tensors and tuple(tensors[key].shape) == tuple(param.shape),
                   f"tensor {key} of shape {tuple(param.shape)} in {onnx_path}",
                   "missing" if key not in tensors else tuple(tensors[key].shape), ModelError)
            param.copy_(torch.from_numpy(tensors[key].copy()))
        biases = {}
        for name, m in convs.items():
            w, b = tensors.get(f"{name}.conv.weight"), tensors.get(f"{name}.conv.bias")
            expect(w is not None and b is not None and w.shape == tuple(m.conv.weight.shape),
                   f"folded conv {name} of shape {tuple(m.conv.weight.shape)} in {onnx_path}",
                   "missing or another shape", ModelError)
            m.conv.weight.copy_(torch.from_numpy(w.copy()))
            biases[name] = torch.from_numpy(b.copy())
            m.bn.weight.fill_(1.0)
            m.bn.bias.copy_(biases[name])
            m.bn.running_mean.zero_()
            m.bn.running_var.fill_(1.0 - m.bn.eps)
        stats: dict[str, tuple] = {}
        hooks = [m.conv.register_forward_hook(
            lambda _mod, _inp, out, name=name: stats.__setitem__(
                name, (out.mean(dim=(0, 2, 3)), out.var(dim=(0, 2, 3), unbiased=False))))
            for name, m in convs.items()]
        model.eval()
        model(_calibration_batch(calibration, imgsz))
        for h in hooks:
            h.remove()
        for name, m in convs.items():
            mean, var = stats[name]
            var = var.clamp_min(2 * m.bn.eps)
            m.bn.weight.copy_(var.sqrt())
            m.bn.bias.copy_(biases[name] + mean)
            m.bn.running_mean.copy_(mean)
            m.bn.running_var.copy_(var - m.bn.eps)
    for p in model.parameters():
        p.requires_grad_(True)
    out_pt = Path(out_pt)
    out_pt.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_pt.with_suffix(".pt.tmp")
    torch.save({"model": model, "epoch": -1, "optimizer": None, "train_args": {},
                "source": str(onnx_path)}, tmp)
    os.replace(tmp, out_pt)
    return out_pt

