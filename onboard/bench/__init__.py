"""Benchmarks, run as ``onboard bench NAME``; each module exposes ``register(subparsers)``.

Benchmarks are commands, not timed assertions: they report ratios measured side by side
in one run (ours against a baseline) and medians over repetitions.
"""

from __future__ import annotations

import argparse

# Each entry: module under onboard.bench that provides register(subparsers).
BENCHMARKS: tuple[str, ...] = ("imagination", "puzzle", "recall", "scenes", "obstruction")


def add_parser(
    subparsers: argparse._SubParsersAction, name: str, module_doc: str | None, **kw
) -> argparse.ArgumentParser:
    """The ``onboard bench NAME`` parser, its ``--help`` description the module
    docstring after its first paragraph, laid out as written."""
    description = module_doc.split("\n\n", 1)[1] if module_doc and "\n\n" in module_doc else None
    return subparsers.add_parser(
        name,
        description=description,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        **kw,
    )
