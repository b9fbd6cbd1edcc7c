"""The stamp every benchmark result file carries: commit, dependency versions, host, date."""

from __future__ import annotations

import datetime
import importlib.metadata
import os
import platform
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("fruitloc", "numpy", "scipy", "opencv-python-headless", "numba", "onnxruntime",
            "torch", "ultralytics")


def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True,
                              check=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def stamp() -> dict:
    """The facts of this run, as a dict (for JSON results)."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            pass
    commit = _git("rev-parse", "--short=10", "HEAD")
    dirty = bool(_git("status", "--porcelain", "--untracked-files=no"))
    return {"commit": commit + ("+dirty" if dirty else ""), "versions": versions,
            "python": platform.python_version(), "host": f"{_cpu()}, {os.cpu_count()} cores",
            "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")}


def stamp_line() -> str:
    """The stamp as one Markdown line (for the result tables)."""
    s = stamp()
    versions = ", ".join(f"{k} {v}" for k, v in s["versions"].items())
    return (f"Stamp: commit `{s['commit']}`, {s['date']}; Python {s['python']}, {versions}; "
            f"host {s['host']}.  ")


def write_report(path: Path, lines: list[str]) -> None:
    """Write a benchmark's Markdown ``lines`` to ``path`` (its folder made) and print them."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
