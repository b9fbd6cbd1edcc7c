"""MkDocs hook: the plots of bench/results/ served beside the pages that include the result
tables (pymdownx.snippets), so a table's ``![...](stereo.png)`` resolves as it does in
bench/results/ itself. Nothing is copied into docs/."""

from __future__ import annotations

from pathlib import Path

from mkdocs.structure.files import File

RESULTS = Path(__file__).resolve().parents[2] / "bench" / "results"


def on_files(files, config):
    for plot in sorted(RESULTS.glob("*.png")):
        if files.get_file_from_path(plot.name) is None:
            files.append(File.generated(config, plot.name, abs_src_path=str(plot)))
    return files
