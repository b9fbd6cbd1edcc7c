"""A disparity map against a rendered scene's truth (``left_depth.png``): end-point error and
the share of pixels off by more than 1 and 3 px, inside the apples and over every surface.

The truth lives in the physical left image; the map in the rectified one. Each left pixel with
a depth ``Z`` is back-projected (``K1``, ``D1``), rotated into the rectified frame and projected
there: its true disparity is ``fx B / Z_rect`` at the rectified pixel it lands on (nearest), where
the estimate is read.
"""

from __future__ import annotations

import cv2
import numpy as np

from fruitloc.errors import expect


def _summary(error_px: np.ndarray, n_truth: int) -> dict:
    err = np.abs(error_px[np.isfinite(error_px)])
    if not len(err):
        return {"n_truth": n_truth, "coverage": 0.0 if n_truth else None, "epe_px_mean": None,
                "epe_px_median": None, "bad1": None, "bad3": None}
    return {"n_truth": n_truth, "coverage": len(err) / n_truth,
            "epe_px_mean": float(err.mean()), "epe_px_median": float(np.median(err)),
            "bad1": float((err > 1).mean()), "bad3": float((err > 3).mean())}


def disparity_errors(scene, disparity_px: np.ndarray) -> dict:
    """``{"apples": ..., "all": ...}``, each with ``n_truth`` (left pixels with a true depth
    that land inside the rectified image), ``coverage`` (share of them with an estimate),
    ``epe_px_mean`` / ``epe_px_median`` (|estimate - truth| over the covered ones), ``bad1`` /
    ``bad3`` (share of covered pixels off by more than 1 / 3 px). ``scene`` is a
    :class:`fruitloc.synth.LoadedScene` with ``left_depth_m``; ``disparity_px`` (H, W) the
    rectified left view's map, NaN where none."""
    depth = scene.left_depth_m
    expect(depth is not None, "a scene with left_depth.png (rendered by this version)",
           str(scene.scene_dir))
    expect(disparity_px.shape == depth.shape, f"a disparity map of shape {depth.shape}",
           disparity_px.shape)
    rig, rect = scene.rig, scene.rig.rectification
    v, u = np.nonzero(np.isfinite(depth))
    z = depth[v, u].astype(np.float64)
    norm = cv2.undistortPoints(np.column_stack([u, v]).astype(np.float64)[:, None], rig.K1,
                               rig.D1)[:, 0]
    points = np.column_stack([norm * z[:, None], z])
    in_rect = points @ np.asarray(rect.left_from_rect)   # rows: (R1 p)^T = p^T R1^T
    h, w = depth.shape
    ur = np.rint(rect.fx_px * in_rect[:, 0] / in_rect[:, 2] + rect.cx_px).astype(np.int64)
    vr = np.rint(rect.fy_px * in_rect[:, 1] / in_rect[:, 2] + rect.cy_px).astype(np.int64)
    inside = (in_rect[:, 2] > 0) & (ur >= 0) & (ur < w) & (vr >= 0) & (vr < h)
    truth = rect.fx_px * rect.baseline_m / in_rect[inside, 2]
    error = disparity_px[vr[inside], ur[inside]] - truth
    apple = scene.left_visible[v[inside], u[inside]] > 0
    return {"apples": _summary(error[apple], int(apple.sum())),
            "all": _summary(error, int(inside.sum()))}


__all__ = ["disparity_errors"]
