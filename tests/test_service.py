"""``fruitloc serve`` and ``fruitloc.client``: the real server, started on a free loopback port
by the tests, and the real client. Every wait is bounded in time, every loop in count."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("grpc", reason="the serve extra (grpcio) is not installed")

from fruitloc.client import LocatorClient, ServiceBusy, ServiceError  # noqa: E402
from fruitloc.errors import InputError  # noqa: E402
from fruitloc.synth import synth_rgbd  # noqa: E402
from scene_helpers import small_scene  # noqa: E402

START_TIMEOUT_S = 180      # the first start on a machine compiles the numba kernels
STOP_TIMEOUT_S = 60


class Server:
    """A ``fruitloc serve`` child process; ``address`` from its ``listening on`` line."""

    def __init__(self, tmp: Path, *args: str) -> None:
        self.log = tmp / f"serve_{os.getpid()}_{time.monotonic_ns()}.log"
        self._err = open(self.log, "w")
        self.proc = subprocess.Popen([sys.executable, "-m", "fruitloc", "serve", "--port", "0",
                                      *args], stdout=subprocess.PIPE, stderr=self._err, text=True)
        deadline = time.monotonic() + START_TIMEOUT_S
        line = ""
        while time.monotonic() < deadline and self.proc.poll() is None:
            ready, _, _ = select.select([self.proc.stdout], [], [], 1.0)
            if ready:
                line = self.proc.stdout.readline()
                break
        if not line.startswith("listening on "):
            self.stop()
            raise AssertionError(f"no 'listening on' line: {line!r}; log: {self.log.read_text()}")
        self.address = line.split()[-1]

    def stop(self, sig=signal.SIGTERM) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self._err.close()
        return self.proc.returncode


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("serve")
    scene = small_scene(root / "stereo", rectified=True)
    frame = synth_rgbd(root / "rgbd", 1, 3, image_wh=(160, 120), progress=False, n_apples=2)[0]
    return root, scene, frame


@pytest.fixture(scope="module")
def server(data):
    root, scene, frame = data
    s = Server(root, "--rig", str(scene / "rig.yaml"), "--intrinsics",
               str(frame / "intrinsics.yaml"), "--segmenter", "color", "--queue", "4",
               "--max-request-mb", "2")
    yield s
    assert s.stop() == 0, s.log.read_text()


def _pair(scene):
    return cv2.imread(str(scene / "left.png")), cv2.imread(str(scene / "right.png"))


def test_health_and_locate_give_the_cli_json(data, server, tmp_path):
    from fruitloc.cli import main

    _, scene, _ = data
    client = LocatorClient(server.address)
    assert client.health()
    status = client.status()
    assert status["ready"] and status["stereo"] and status["rgbd"] and status["queue_size"] == 4
    left, right = _pair(scene)
    doc = client.locate(left, right)
    assert main(["locate", "--left", str(scene / "left.png"), "--right",
                 str(scene / "right.png"), "--rig", str(scene / "rig.yaml"), "--segmenter",
                 "color", "--json", str(tmp_path / "cli.json")]) == 0
    cli = json.loads((tmp_path / "cli.json").read_text())
    assert doc["schema_version"] == cli["schema_version"] and doc["frame"] == cli["frame"]
    assert doc["fruits"] and [f["position_m"] for f in doc["fruits"]] == [
        f["position_m"] for f in cli["fruits"]]
    # shared memory (the default on loopback), raw and PNG-encoded arrays and a file's bytes
    # give the same apples
    assert client.encoding == "shared"
    raw = LocatorClient(server.address, encoding="raw").locate(left, right)
    png = LocatorClient(server.address, encoding="png").locate(left, right)
    files = client.locate((scene / "left.png").read_bytes(), (scene / "right.png").read_bytes())
    for other in (raw, png, files):
        assert [f["position_m"] for f in other["fruits"]] == [f["position_m"] for f in doc["fruits"]]


def test_pose_from_arrays_and_from_files(data, server):
    from fruitloc.rgbd import PoseLocator, load_frame
    from fruitloc.segmentation import make_segmenter

    _, _, frame_dir = data
    frame = load_frame(frame_dir / "color.png", frame_dir / "depth.png",
                       frame_dir / "intrinsics.yaml")
    client = LocatorClient(server.address)
    doc = client.pose(frame.color_bgr, frame.depth_m)
    assert doc["frame"] == "color_camera_optical"
    here = PoseLocator(frame.intrinsics, segmenter=make_segmenter("color")).locate(
        frame.color_bgr, frame.depth_m)
    assert [f["position_m"] for f in doc["fruits"]] == pytest.approx(
        [list(a.position_m) for a in here.apples], abs=1e-6)
    files = client.pose((frame_dir / "color.png").read_bytes(),
                        (frame_dir / "depth.png").read_bytes())
    assert len(files["fruits"]) == len(doc["fruits"])
    units = np.nan_to_num(frame.depth_m * 1000).round().astype(np.uint16)
    assert len(client.pose(frame.color_bgr, units, depth_scale_m=0.001)["fruits"]) == len(
        doc["fruits"])


def test_bad_requests_get_the_cli_message_and_the_server_goes_on(data, server):
    from fruitloc.service import locator_pb2 as pb

    _, scene, _ = data
    client = LocatorClient(server.address)
    left, right = _pair(scene)
    cases = [((b"not an image", right), "OpenCV can read"),
             ((left[:100], right), "same size"),
             ((left[:, :, 0].copy(), right), "BGR uint8"),
             ((cv2.resize(left, (160, 120)), cv2.resize(right, (160, 120))), "rig")]
    for (l_img, r_img), words in cases:
        with pytest.raises(InputError, match=words):
            client.locate(l_img, r_img)
    with pytest.raises(InputError, match="left image, got none"):
        client._call(client._stub.Locate, pb.LocateRequest())
    bad_raw = pb.LocateRequest(left=pb.Image(raw=pb.RawImage(height=240, width=320, channels=3,
                                                             dtype="uint8", data=b"\0" * 10)),
                               right=pb.Image(encoded=(scene / "right.png").read_bytes()))
    with pytest.raises(InputError, match="230400 bytes"):
        client._call(client._stub.Locate, bad_raw)
    bad_shared = pb.LocateRequest(left=pb.Image(shared=pb.SharedImage(
        name="fruitloc_nosuchsegment", height=240, width=320, channels=3, dtype="uint8")),
        right=pb.Image(encoded=(scene / "right.png").read_bytes()))
    with pytest.raises(InputError, match="shared memory .* got none"):
        client._call(client._stub.Locate, bad_shared)
    bad_shared.left.shared.name = "../etc/passwd"
    with pytest.raises(InputError, match="named fruitloc_"):
        client._call(client._stub.Locate, bad_shared)
    # a server that cannot see the client's segments: the client goes on with raw images
    blind = LocatorClient(server.address, encoding="shared")
    blind._shared.put = lambda field, array: "fruitloc_elsewhere"
    assert blind.locate(left, right)["fruits"] and blind.encoding == "raw"
    with pytest.raises(InputError, match="depth"):                 # a colour image as depth
        client.pose(np.zeros((120, 160, 3), np.uint8), (scene / "left.png").read_bytes())
    # raw images over --max-request-mb 2: refused by the transport, not a crash (in shared
    # memory only their names travel: the rig's size check answers)
    with pytest.raises(ServiceError) as info:
        LocatorClient(server.address, encoding="raw").locate(
            np.zeros((960, 1280, 3), np.uint8), np.zeros((960, 1280, 3), np.uint8))
    assert info.value.code == "RESOURCE_EXHAUSTED" and not isinstance(info.value, ServiceBusy)
    assert client.health()
    assert client.locate(left, right)["fruits"]


def test_concurrent_clients_and_a_client_that_leaves(data, server):
    _, scene, _ = data
    left, right = _pair(scene)
    results, errors = [], []

    def work():
        client = LocatorClient(server.address)
        for _ in range(3):
            try:
                results.append(len(client.locate(left, right)["fruits"]))
            except ServiceBusy:
                errors.append("busy")

    threads = [threading.Thread(target=work) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert len(results) + len(errors) == 9 and results and len(set(results)) == 1
    # a client that gives up at once (its deadline passes mid-request): the server goes on
    impatient = LocatorClient(server.address, timeout_s=0.001)
    with pytest.raises(ServiceError) as info:
        impatient.locate(left, right)
    assert info.value.code == "DEADLINE_EXCEEDED"
    assert LocatorClient(server.address).locate(left, right)["fruits"]


def test_a_burst_beyond_the_queue_is_refused_not_stalled_and_sigterm_drains(data):
    root, scene, _ = data
    s = Server(root, "--rig", str(scene / "rig.yaml"), "--segmenter", "color", "--queue", "0")
    try:
        left, right = _pair(scene)
        outcome: list[str] = []

        def one():
            try:
                LocatorClient(s.address).locate(left, right)
                outcome.append("ok")
            except ServiceBusy:
                outcome.append("busy")

        threads = [threading.Thread(target=one) for _ in range(12)]
        start = time.monotonic()
        for t in threads:
            t.start()
        for t in threads:
            t.join(60)
        assert len(outcome) == 12 and "ok" in outcome and "busy" in outcome, outcome
        assert time.monotonic() - start < 30          # refused at once, not queued
        # SIGTERM while a request runs: it completes, then the server exits 0
        done: list[dict] = []
        runner = threading.Thread(target=lambda: done.append(
            LocatorClient(s.address).locate(left, right)))
        runner.start()
        client = LocatorClient(s.address)
        for _ in range(2000):                              # until the request is in
            if client.status()["queued"] >= 1 or done:
                break
        code = s.stop()
        runner.join(60)
        assert code == 0 and done and done[0]["fruits"], s.log.read_text()
        log = s.log.read_text()
        assert "stopping" in log and "stopped" in log and log.count(" ok ") >= 2
        assert not LocatorClient(s.address).health(timeout_s=1)
    finally:
        s.stop()


def test_keeping_large_buffers_is_a_plain_switch():
    from fruitloc.service._memory import keep_large_buffers

    assert keep_large_buffers() in (True, False)      # False off glibc: nothing changed
    assert keep_large_buffers() in (True, False)      # and again: idempotent


def test_serve_needs_a_rig_or_intrinsics(capsys):
    from fruitloc.cli import _serve, main
    from fruitloc.service import DEFAULT_MAX_REQUEST_MB, DEFAULT_QUEUE

    assert main(["serve"]) == 2
    assert "--rig" in capsys.readouterr().err
    # the CLI's defaults (kept there so that --help imports no grpc) are the service's
    assert (_serve.DEFAULT_QUEUE, _serve.DEFAULT_MAX_REQUEST_MB) == (DEFAULT_QUEUE,
                                                                     DEFAULT_MAX_REQUEST_MB)


def test_serve_refuses_an_input_scale_its_segmenter_cannot_take(data, capsys):
    from fruitloc.cli import main

    root, scene, _ = data
    assert main(["serve", "--rig", str(scene / "rig.yaml"), "--segmenter", "color",
                 "--input-scale", "0.5"]) == 2
    assert "runs a YOLO model" in capsys.readouterr().err


def test_serve_passes_the_orchards_sizes_to_the_stereo_locator(data, capsys):
    from fruitloc.camera import load_rig
    from fruitloc.cli import main
    from fruitloc.service import LocatorService, ServeConfig

    root, scene, _ = data
    service = LocatorService(ServeConfig(rig=load_rig(scene / "rig.yaml"), segmenter="color",
                                         diameter_range_m=(0.055, 0.095)))
    assert service._stereo_config.diameter_range_m == (0.055, 0.095)
    with pytest.raises(SystemExit):
        main(["serve", "--rig", str(scene / "rig.yaml"), "--diameter-mm", "95,55"])
    assert "--diameter-mm" in capsys.readouterr().err


def test_a_port_in_use_or_a_host_not_of_this_machine_is_refused(data, server):
    from fruitloc.camera import load_rig
    from fruitloc.service import LocatorServer, ServeConfig

    root, scene, _ = data
    rig = load_rig(scene / "rig.yaml")
    taken = int(server.address.rpartition(":")[2])
    # gRPC would share the running server's port (SO_REUSEPORT) and split its clients
    for host, port in (("127.0.0.1", taken), ("999.1.1.1", 0)):
        other = LocatorServer(ServeConfig(rig=rig, segmenter="color", host=host, port=port))
        with pytest.raises(OSError, match="could not listen"):
            other.start()
