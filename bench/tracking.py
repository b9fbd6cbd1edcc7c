"""AppleTracker's cost per frame with 50 tracked apples (target: <= 2 ms on this machine).

Usage: .venv/bin/python bench/tracking.py [--frames 300] [--md bench/results/tracking.md]

50 apples along 2.5 m of row; a camera stepping 1 cm a frame sees those within 0.5 m of it
(about 20 a frame), each with 3 mm noise and its covariance; the first 50 frames (the tracks
being founded) are not timed; median and p95 of ``update`` over the rest.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from stamp import stamp_line

from fruitloc.tracking import AppleTracker

REPO = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--md", type=Path, default=REPO / "bench" / "results" / "tracking.md")
    args = p.parse_args(argv)
    rng = np.random.default_rng(0)
    apples = np.column_stack([np.linspace(0, 2.5, 50), rng.uniform(-0.2, 0.2, 50),
                              rng.uniform(0.8, 1.8, 50)])
    tracker, times, seen = AppleTracker(), [], []
    cov = (np.eye(3) * 0.003 ** 2).tolist()
    for k in range(args.frames):
        x = (k % 250) * 0.01
        near = apples[np.abs(apples[:, 0] - x) < 0.5]
        obs = [{"position_m": (a + rng.normal(0, 0.003, 3)).tolist(), "position_cov_m2": cov}
               for a in near]
        start = time.perf_counter()
        tracker.update(np.eye(4), obs)
        if k >= 50:
            times.append((time.perf_counter() - start) * 1e3)
            seen.append(len(obs))
    lines = ["# Tracking cost", "", f"Command: `.venv/bin/python bench/tracking.py --frames "
             f"{args.frames}`  ", stamp_line(), "",
             f"{len(tracker.tracks)} tracks at the end; {np.median(seen):.0f} observations a "
             f"frame (median); `AppleTracker.update` per frame: median "
             f"**{np.median(times):.2f} ms**, p95 {np.percentile(times, 95):.2f} ms "
             f"({len(times)} frames)."]
    args.md.parent.mkdir(parents=True, exist_ok=True)
    args.md.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
