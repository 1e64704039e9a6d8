"""The ``edgeseg`` command: subcommands, and one place that turns errors into exit codes.

User mistakes (``EdgesegError``) print one line and exit 2; anything else is a failure:
traceback, exit 1. Ctrl-C exits 130 after the subcommand has left its outputs valid; SIGTERM
(``kill``, a service manager, a cluster cancelling a job) takes the same path and exit code,
as it does in ``edgeseg train``.
"""

from __future__ import annotations

import argparse
import signal
import sys
import traceback
from collections.abc import Sequence

from edgeseg import __version__
from edgeseg.cli import (
    annotate,
    bench,
    encode,
    evaluate,
    export,
    extract,
    profiling,
    run,
    segment,
    synth,
    train,
    tune_crf,
)
from edgeseg.errors import EdgesegError

SUBCOMMANDS = (encode, synth, train, evaluate, export, segment, profiling, run, extract, annotate,
               bench, tune_crf)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="edgeseg", description="RGB-D semantic segmentation for warehouse robots.")
    parser.add_argument("--version", action="version", version=f"edgeseg {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in SUBCOMMANDS:
        module.add_parser(sub)
    return parser


def _interrupt(signum: int, frame: object) -> None:
    """SIGTERM raises what Ctrl-C raises, so every cleanup written for Ctrl-C (temporary
    folders, resumable states, partial datasets) runs for it too."""
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    # Python's default SIGTERM ends the process without unwinding: no finally, no cleanup.
    # Only the main thread may install handlers (main() called from a worker thread keeps them).
    previous = None
    try:
        previous = signal.signal(signal.SIGTERM, _interrupt)
    except ValueError:
        pass
    try:
        return int(args.run(args) or 0)
    except EdgesegError as err:
        print(f"edgeseg {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"edgeseg {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception:  # a failure, not a user mistake: show everything
        traceback.print_exc()
        print(f"edgeseg {args.command}: failed (see the traceback above)", file=sys.stderr)
        return 1
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    raise SystemExit(main())
