"""The ``onboard`` command line (names fixed by DESIGN.md, "Command-line surface").

Commands print human progress on stderr; with ``--json`` exactly one JSON document goes
to stdout.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Sequence
from typing import Any

from onboard import __version__
from onboard.bench import BENCHMARKS
from onboard.errors import OnboardError


def emit_json(doc: Any) -> None:
    """Write one machine-readable JSON document to stdout."""
    json.dump(doc, sys.stdout, indent=2, sort_keys=False)
    sys.stdout.write("\n")
    sys.stdout.flush()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="onboard",
        description="Onboard planner for e-pucks that clear obstructions by pushing objects.",
    )
    parser.add_argument("--version", action="version", version=f"onboard {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    bench = commands.add_parser(
        "bench",
        help="run a benchmark (json)",
        description="Benchmarks: ratios against a baseline measured side by side in one run.",
    )
    benches = bench.add_subparsers(dest="benchmark", required=True, metavar="BENCHMARK")
    for name in BENCHMARKS:
        importlib.import_module(f"onboard.bench.{name}").register(benches)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except OnboardError as exc:
        print(f"onboard: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("onboard: interrupted", file=sys.stderr)
        return 130
