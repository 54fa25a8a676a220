"""What every command prints and how it fails: one JSON document on stdout, one line per
error on stderr.

Commands print human progress on stderr; with ``--json`` exactly one JSON document goes
to stdout (:func:`emit_json`). An error a user can meet (:class:`~onboard.errors.
OnboardError`) is one line, ``PROG: error: …`` naming the input and what to do, with
exit status 2, as argparse does for a bad option; an interrupt exits 130.
Benchmarks and both command lines (``onboard``, ``sim-hw``) use this module, so that a
benchmark never imports a command line.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

from onboard.errors import OnboardError

__all__ = ["EXIT_INTERRUPTED", "EXIT_USAGE", "emit_json", "run_command"]

EXIT_USAGE = 2  # a bad input, as argparse exits for a bad option
EXIT_INTERRUPTED = 130  # 128 + SIGINT


def emit_json(doc: Any) -> None:
    """Write one machine-readable JSON document to stdout."""
    json.dump(doc, sys.stdout, indent=2, sort_keys=False)
    sys.stdout.write("\n")
    sys.stdout.flush()


def run_command(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run the chosen command (``args.func``); its exit status, 2 with
    one line on stderr for an :class:`OnboardError`, 130 on an interrupt."""
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except OnboardError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{parser.prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
