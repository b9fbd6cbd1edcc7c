"""Tracking: its cost per frame with 50 tracked apples (target: <= 2 ms on this machine), and on
a rendered sequence its id switches, fragmentations and the fused error by number of views.

Usage: .venv/bin/python bench/tracking.py [--frames 300] [--md bench/results/tracking.md]

Cost: 50 apples along 2.5 m of row; a camera stepping 1 cm a frame sees those within 0.5 m of
it (about 20 a frame), each with 3 mm noise and its covariance; the first 50 frames (the
tracks being founded) are not timed; median and p95 of ``update`` over the rest.
Sequence: ``fruitloc synth sequence`` (seed 0, 20 frames of 1280x960, the camera moving 0.6 m
along the row; bench/out/sequence) and ``fruitloc track`` with the default segmenter; the
fused centre error (median by the number of views) against the single-frame error, and a plot
(tracking.png beside the Markdown).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from stamp import stamp_line, write_report

from fruitloc.tracking import AppleTracker

REPO = Path(__file__).resolve().parents[1]


def sequence_lines(plot_path: Path) -> list[str]:
    import json
    import tempfile

    from fruitloc.cli import main as cli
    from fruitloc.synth import synth_sequence

    folder = REPO / "bench" / "out" / "sequence"
    if not (folder / "truth_base.json").is_file():
        synth_sequence(folder, 20, 0, path_m=0.6)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "tracks.json"
        cli(["track", "--frames", str(folder), "--out", str(out)])
        e = json.loads(out.read_text())["evaluation"]
    curve = e["fused_error_mm_by_views"]
    views = sorted(int(n) for n in curve)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 3.6), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.plot(views, [curve[str(n)]["median"] for n in views], "o-", label="fused (median)")
    ax.axhline(e["single_frame_error_mm"]["median"], color="grey", ls="--",
               label="one frame (median)")
    ax.set_xlabel("views fused")
    ax.set_ylabel("centre error (mm)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(plot_path)
    rows = [f"| {n} | {curve[str(n)]['n']} | {curve[str(n)]['median']:.2f} |" for n in views]
    return ["", f"Rendered sequence (seed 0, 20 frames, 0.6 m; `fruitloc track`, default "
            f"segmenter): {e['true_apples_seen']} true apples seen, {e['tracks']} tracks, "
            f"{e['id_switches']} id switches, {e['fragmentations']} fragmentations; single-frame "
            f"error median {e['single_frame_error_mm']['median']:.2f} mm over "
            f"{e['single_frame_error_mm']['n']} observations. Fused error by views "
            f"(`{plot_path.name}`):", "", "| views | tracks | fused error median mm |",
            "|---:|---:|---:|", *rows]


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
    lines = ["# Tracking", "", f"Command: `.venv/bin/python bench/tracking.py --frames "
             f"{args.frames}`  ", stamp_line(), "",
             f"{len(tracker.tracks)} tracks at the end; {np.median(seen):.0f} observations a "
             f"frame (median); `AppleTracker.update` per frame: median "
             f"**{np.median(times):.2f} ms**, p95 {np.percentile(times, 95):.2f} ms "
             f"({len(times)} frames)."]
    lines += sequence_lines(args.md.with_suffix(".png"))
    write_report(args.md, lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
