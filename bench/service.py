"""The locator service's cost: added latency over the in-process pipeline and throughput.

Usage (from the repository root; the stereo development set must exist, bench/stereo.py
renders it):

    .venv/bin/python bench/service.py [--runs 15] [--seconds 20] [--md bench/results/service.md]

One 1280x960 pair of the stereo development set (scene 0), the default segmenter. In process:
``StereoLocator.locate``, ``--runs`` times. Through ``fruitloc serve`` on a loopback port, with
``fruitloc.client.LocatorClient``: the added latency of each request is its round trip at the
client less the pipeline's own ``timing_ms.total`` that the server reports for it (so both
are one request's); shared memory (the client's default for a server on its machine), raw
arrays (as to another machine) and PNG (encoded by the client, decoded by the server: both
counted). Throughput: 1, 2 and 4 clients (the default encoding), each on its own thread
sending pairs back to back for ``--seconds``; pairs per second served. Medians over the runs.
"""

from __future__ import annotations

import argparse
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
from stamp import stamp_line, write_report

from fruitloc.camera import load_rig
from fruitloc.client import LocatorClient, ServiceBusy
from fruitloc.pipeline import StereoConfig, StereoLocator

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "bench" / "out" / "stereo_dev" / "scene_0000"


def start_server(rig: Path) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([sys.executable, "-m", "fruitloc", "serve", "--rig", str(rig),
                             "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            text=True)
    ready, _, _ = select.select([proc.stdout], [], [], 300)
    line = proc.stdout.readline() if ready else ""
    if not line.startswith("listening on "):
        proc.kill()
        raise SystemExit(f"the server did not start: {line!r}")
    return proc, line.split()[-1]


def added_latency_ms(address: str, left, right, encoding: str, runs: int) -> tuple[float, float]:
    """(median added ms, median round trip ms) of ``runs`` requests."""
    client = LocatorClient(address, encoding=encoding, timeout_s=120)
    client.locate(left, right)                               # the channel's first use
    added, trips = [], []
    for _ in range(runs):
        start = time.perf_counter()
        doc = client.locate(left, right)
        trip = (time.perf_counter() - start) * 1e3
        trips.append(trip)
        added.append(trip - doc["timing_ms"]["total"])
    return float(np.median(added)), float(np.median(trips))


def throughput(address: str, left, right, clients: int, seconds: float) -> tuple[float, int]:
    """(pairs per second served, requests refused as busy) with ``clients`` threads."""
    served, busy = [0] * clients, [0] * clients
    stop_at = time.perf_counter() + seconds

    def work(k: int) -> None:
        client = LocatorClient(address, timeout_s=120)
        for _ in range(10_000):                              # bounded, whatever the speed
            if time.perf_counter() >= stop_at:
                return
            try:
                client.locate(left, right)
                served[k] += 1
            except ServiceBusy:
                busy[k] += 1
                time.sleep(0.01)

    start = time.perf_counter()
    threads = [threading.Thread(target=work, args=(k,)) for k in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(seconds + 120)
    return sum(served) / (time.perf_counter() - start), sum(busy)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=15)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--md", type=Path, default=REPO / "bench" / "results" / "service.md")
    args = p.parse_args(argv)
    if not SCENE.is_dir():
        raise SystemExit(f"{SCENE} is missing: run bench/stereo.py --seed 1 first")
    left, right = cv2.imread(str(SCENE / "left.png")), cv2.imread(str(SCENE / "right.png"))
    locator = StereoLocator(load_rig(SCENE / "rig.yaml"), StereoConfig())
    locator.locate(left, right)
    local = []
    for _ in range(args.runs):
        start = time.perf_counter()
        locator.locate(left, right)
        local.append((time.perf_counter() - start) * 1e3)
    del locator
    proc, address = start_server(SCENE / "rig.yaml")
    try:
        shm_added, shm_trip = added_latency_ms(address, left, right, "shared", args.runs)
        raw_added, raw_trip = added_latency_ms(address, left, right, "raw", args.runs)
        png_added, png_trip = added_latency_ms(address, left, right, "png", args.runs)
        rates = {n: throughput(address, left, right, n, args.seconds) for n in (1, 2, 4)}
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(60)
    local_ms = float(np.median(local))
    lines = ["# Locator service: added latency and throughput", "",
             f"Command: `.venv/bin/python bench/service.py --runs {args.runs} --seconds "
             f"{args.seconds:g}`  ", stamp_line(), "",
             f"One 1280x960 pair (stereo development set, scene 0), default segmenter, "
             f"`fruitloc serve` on 127.0.0.1; medians of {args.runs} requests.", "",
             "| | ms |", "|---|---:|",
             f"| in process (`StereoLocator.locate`) | {local_ms:.1f} |",
             f"| through the service, shared memory (the default on this machine): round trip "
             f"| {shm_trip:.1f} |",
             f"| added by the service, shared memory (round trip - the server's pipeline time) "
             f"| **{shm_added:.1f}** |",
             f"| through the service, raw arrays (another machine): round trip | {raw_trip:.1f} |",
             f"| added by the service, raw arrays | {raw_added:.1f} |",
             f"| through the service, PNG: round trip | {png_trip:.1f} |",
             f"| added by the service, PNG (encoding and decoding included) | {png_added:.1f} |",
             "", "| clients | pairs per second | refused (busy) |", "|---:|---:|---:|",
             f"| in process, one after another | {1e3 / local_ms:.2f} | - |"]
    lines += [f"| {n} | {rate:.2f} | {busy} |" for n, (rate, busy) in rates.items()]
    write_report(args.md, lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
