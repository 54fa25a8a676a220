"""Benchmarks, run as ``onboard bench NAME``; each module exposes ``register(subparsers)``.

Benchmarks are commands, not timed assertions: they report ratios measured side by side
in one run (ours against a baseline) and medians over repetitions.
"""

# Each entry: module under onboard.bench that provides register(subparsers).
BENCHMARKS: tuple[str, ...] = ("imagination", "puzzle", "recall", "scenes", "obstruction")
