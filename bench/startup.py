"""The command line's own start-up cost: ``fruitloc --version``, ``fruitloc locate --help``, and
a whole ``fruitloc locate`` of one 1280x960 pair against the pipeline time it reports.

Usage (from the repository root; the stereo development set must exist):

    .venv/bin/python bench/startup.py [--runs 5] [--md bench/results/startup.md]

Each command runs ``--runs`` times as a fresh process; medians. The start-up cost of a locate
is its wall time less the ``timing_ms.total`` its JSON reports (the pipeline's own time).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from stamp import stamp_line, write_report

REPO = Path(__file__).resolve().parents[1]
FRUITLOC = [sys.executable, "-m", "fruitloc"]
SCENE = REPO / "bench" / "out" / "stereo_dev" / "scene_0000"


def wall_s(args: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(FRUITLOC + args, check=True, capture_output=True)
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--md", type=Path, default=REPO / "bench" / "results" / "startup.md")
    args = p.parse_args(argv)
    rows = [("`fruitloc --version`", [wall_s(["--version"]) for _ in range(args.runs)]),
            ("`fruitloc locate --help`", [wall_s(["locate", "--help"]) for _ in range(args.runs)])]
    walls, costs = [], []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "r.json"
        for _ in range(args.runs):
            wall = wall_s(["locate", "--left", str(SCENE / "left.png"), "--right",
                           str(SCENE / "right.png"), "--rig", str(SCENE / "rig.yaml"),
                           "--json", str(out)])
            walls.append(wall)
            costs.append(wall - json.loads(out.read_text())["timing_ms"]["total"] / 1e3)
    rows += [("`fruitloc locate`, one 1280x960 pair (default segmenter): wall", walls),
             ("of which start-up (wall - the pipeline's own `timing_ms.total`)", costs)]
    lines = ["# Command-line start-up", "", f"Command: `.venv/bin/python bench/startup.py "
             f"--runs {args.runs}`  ", stamp_line(), "",
             f"Medians of {args.runs} fresh processes (the numba kernels' cache warm).", "",
             "| what | seconds |", "|---|---:|"]
    lines += [f"| {name} | {np.median(v):.2f} |" for name, v in rows]
    write_report(args.md, lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
