"""Command line: ``fruitloc locate | pose | serve | track | synth stereo|rgbd|sequence |
calibrate | handeye | demo | eval stereo|detect|pose | data convert|show | segment | train |
simulate picking``.

A thin layer, one module per command (``add_parser(sub)`` and ``run(args)``): arguments become
frozen config dataclasses at once and go to the pipelines. A
:class:`~fruitloc.errors.FruitlocError` becomes one line on stderr and exit code 2, never a
traceback; in batch mode a bad item is reported, skipped and counted. The parsers import
nothing heavy, so ``fruitloc --help`` and ``--version`` are quick.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import warnings
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

from fruitloc import __version__
from fruitloc.cli import (_calibrate, _data, _demo, _eval, _handeye, _locate, _pose, _segment,
                          _serve, _simulate, _synth, _track, _train)
from fruitloc.cli._common import EXIT_BAD_INPUT
from fruitloc.cli._locate import find_pairs
from fruitloc.errors import FruitlocError, FruitlocWarning

#: command name -> its module (``add_parser``, ``run``), in the order ``--help`` lists them
COMMANDS = {"locate": _locate, "pose": _pose, "serve": _serve, "track": _track, "synth": _synth,
            "calibrate": _calibrate, "handeye": _handeye, "demo": _demo, "eval": _eval, "data": _data,
            "segment": _segment, "train": _train, "simulate": _simulate}


class _Parser(argparse.ArgumentParser):
    """Usage mistakes as every other error: one line on stderr and exit code 2 (argparse's
    own prints the whole usage first), with where to find the options."""

    def error(self, message: str):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (`{self.prog} --help` lists "
                                  "the options)\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``fruitloc`` parser with every command's sub-parser."""
    parser = _Parser(
        prog="fruitloc", description="3D apple positions for picking robots, from calibrated "
        "stereo pairs; with synthetic ground truth, evaluation, datasets and training.")
    parser.add_argument("--version", action="version", version=f"fruitloc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for module in COMMANDS.values():
        module.add_parser(sub)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, so that it unwinds as after Ctrl-C: temporary
    files removed, a batch's summary.json written."""


EXIT_INTERRUPTED = 130   # 128 + SIGINT
EXIT_TERMINATED = 143    # 128 + SIGTERM


@contextmanager
def _cli_signals_and_warnings(sigterm: bool = True) -> Iterator[None]:
    """SIGTERM raises :class:`Terminated` (with ``sigterm``); a
    :class:`~fruitloc.errors.FruitlocWarning` prints as one line ``fruitloc: warning: ...``.
    Both undone on the way out (main is called in tests, and by programs that embed the CLI)."""
    def on_sigterm(signum, frame):
        raise Terminated()

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, FruitlocWarning):
            print(f"fruitloc: warning: {message}", file=sys.stderr)
        else:
            default_show(message, category, filename, lineno, file, line)

    old_handler = None
    main_thread = sigterm and threading.current_thread() is threading.main_thread()
    if main_thread:
        old_handler = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        with warnings.catch_warnings():
            default_show = warnings.showwarning
            warnings.showwarning = show
            warnings.simplefilter("always", FruitlocWarning)
            yield
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, old_handler if old_handler is not None
                          else signal.SIG_DFL)

def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``fruitloc`` command; returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        # training keeps SIGTERM's default: its checkpoints are its own resume points, and
        # its data-loading workers must not inherit a handler
        with _cli_signals_and_warnings(sigterm=args.command != "train"):
            return COMMANDS[args.command].run(args)
    except FruitlocError as exc:
        print(f"fruitloc: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Terminated:
        print("fruitloc: terminated", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print("fruitloc: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as exc:  # unwritable output folder, disk full, ...
        if isinstance(exc, (FileExistsError, NotADirectoryError)) and exc.filename:
            # a file where a folder must be
            print(f"fruitloc: error: expected a folder (for the outputs) at or above "
                  f"{exc.filename}, got a file there", file=sys.stderr)
        else:
            print(f"fruitloc: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "),
                  file=sys.stderr)
        return EXIT_BAD_INPUT


__all__ = ["COMMANDS", "EXIT_BAD_INPUT", "build_parser", "find_pairs", "main"]
