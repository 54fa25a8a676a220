"""Benchmarks, run as ``onboard bench NAME``; each module exposes ``register(subparsers)``.

Benchmarks are commands, not timed assertions: they report ratios measured side by side
in one run (ours against a baseline) and medians over repetitions. Options are checked
before any work starts (:func:`check_count`, :func:`check_seed`, :func:`check_seconds`):
a value that would crash the run or make it meaningless is refused, naming the flag.
"""

from __future__ import annotations

import argparse
import math
import re

from onboard.errors import ConfigError

__all__ = [
    "BENCHMARKS",
    "add_parser",
    "check_count",
    "check_seconds",
    "check_seed",
    "plain_text",
]

# Each entry: module under onboard.bench that provides register(subparsers).
BENCHMARKS: tuple[str, ...] = (
    "imagination",
    "puzzle",
    "recall",
    "scenes",
    "obstruction",
    "daemon",
    "faults",
    "swarm",
)

# Inline markup never spans a blank line (a paragraph break), but may span a line break.
_SPAN = r"(?:(?!\n[ \t]*\n)[^`])+?"
_ROLE = re.compile(r":(?:[a-z]+:)?[a-z]+:`(" + _SPAN + r")`")  # :func:`x`, :py:class:`x`
_LITERAL = re.compile(r"``(" + _SPAN + r")``")
_INTERPRETED = re.compile(r"(?<![`\w])`(" + _SPAN + r")`(?![`\w])")  # `x`, the default role
_STRONG = re.compile(r"\*\*(?=\S)((?:(?!\n[ \t]*\n).)+?)(?<=\S)\*\*", re.DOTALL)
# A lone * opens emphasis only before a non-space: "* item" stays a bullet.
_EMPHASIS = re.compile(r"(?<![\w*\\])\*(?=[^\s*])((?:(?!\n[ \t]*\n)[^*])+?)(?<=[^\s*])\*(?![\w*])")
_LITERAL_BLOCK = re.compile(r"(\S)::$|[ \t]+::$|^::$", re.MULTILINE)
_EXPLICIT_TITLE = re.compile(r"(.*?)\s*<[^<>]+>", re.DOTALL)


def _role_text(match: re.Match[str]) -> str:
    """What Sphinx shows for a cross-reference: the explicit title of ``title <target>``,
    the last component of ``~a.b.c``, else the target (never containing spaces, so a
    line break inside it is dropped)."""
    text = match.group(1)
    titled = _EXPLICIT_TITLE.fullmatch(text)
    if titled:
        return titled.group(1)
    target = "".join(text.split()).lstrip("!")
    if target.startswith("~"):
        return target[1:].rsplit(".", 1)[-1]
    return target


def plain_text(doc: str) -> str:
    """reStructuredText as a terminal shows it: the inline markup of Sphinx docstrings
    (``literal``, :role:`target`, `interpreted`, **strong**, *emphasis*, a paragraph's
    closing ``::``) replaced by its text; the layout (lines, bullets, indents) kept."""
    text = _ROLE.sub(_role_text, doc)
    text = _LITERAL.sub(r"\1", text)
    text = _INTERPRETED.sub(r"\1", text)
    text = _STRONG.sub(r"\1", text)
    text = _EMPHASIS.sub(r"\1", text)
    return _LITERAL_BLOCK.sub(lambda m: f"{m.group(1)}:" if m.group(1) else "", text)


def add_parser(
    subparsers: argparse._SubParsersAction, name: str, module_doc: str | None, **kw
) -> argparse.ArgumentParser:
    """The ``onboard bench NAME`` parser, its ``--help`` description the module
    docstring after its first paragraph, laid out as written, its markup rendered as
    plain text (:func:`plain_text`)."""
    description = module_doc.split("\n\n", 1)[1] if module_doc and "\n\n" in module_doc else None
    return subparsers.add_parser(
        name,
        description=None if description is None else plain_text(description),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        **kw,
    )


def check_count(
    value: int, flag: str, *, hint: str, minimum: int = 1, maximum: int | None = None
) -> int:
    """``value`` if ``minimum <= value <= maximum``, else a :class:`ConfigError` naming
    ``flag``."""
    if maximum is not None and not minimum <= value <= maximum:
        raise ConfigError(f"must be {minimum}..{maximum}, got {value}", subject=flag, hint=hint)
    if value < minimum:
        raise ConfigError(f"must be at least {minimum}, got {value}", subject=flag, hint=hint)
    return value


def check_seed(value: int, flag: str = "--seed") -> int:
    """A seed numpy's generators accept (a non-negative integer)."""
    return check_count(value, flag, minimum=0, hint="a seed is an integer >= 0")


def check_seconds(value: float, flag: str, *, hint: str) -> float:
    """A positive, finite number of seconds (a budget: nan, inf, 0 and less are refused)."""
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(
            f"must be a positive number of seconds, got {value:g}", subject=flag, hint=hint
        )
    return value
