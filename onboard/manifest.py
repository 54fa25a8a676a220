"""JSON documents the product reads: the one reader of a JSON file, and of what the
product writes with a version.

Datasets (``manifest.json`` of ``sim-hw dataset``), recall models (``manifest.json`` of
``onboard recall fit``) and plans (``onboard plan --out``) are JSON objects carrying
``format_version``; scene files are JSON without one. Reading any of them fails the same
way everywhere — missing, a folder, unreadable, not UTF-8, not JSON, not the kind of
document asked for, another version — with an error that names the file and says how to
make a good one. Writing one is :func:`write_text_atomic`: readers see the old file or
the new one, never a part.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Collection
from pathlib import Path
from typing import Any

from onboard.errors import OnboardError

__all__ = ["read_json", "read_versioned_json", "versioned_document", "write_text_atomic"]


def write_text_atomic(path: str | Path, text: str, *, durable: bool = False) -> Path:
    """Replace the file at ``path`` by ``text`` at once: written to a temporary file of
    this process beside it, then renamed over it (on failure the temporary file is
    removed and the OSError raised). ``durable`` also flushes it to the disk before the
    rename, so that what a caller does next (a vote sent) never outlives it in a crash."""
    p = Path(path)
    tmp = p.with_name(f"{p.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            if durable:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, p)
    except OSError:
        tmp.unlink(missing_ok=True)
        raise
    return p


def read_json(path: str | Path, *, error: type[OnboardError], kind: str, remedy: str) -> Any:
    """The JSON value in the file at ``path``: ``error`` naming the file when it is
    missing, a folder, unreadable, not UTF-8 or not JSON (nesting too deep included).

    ``kind`` names the document in the messages ("plan", "scene"); ``remedy`` is the
    hint of every error.
    """
    p = Path(path)
    if not p.exists():
        raise error(f"missing {kind}", subject=str(p), hint=remedy)
    if p.is_dir():
        raise error(f"{kind} is a folder, not a file", subject=str(p), hint=remedy)
    if not p.is_file():  # a named pipe or a device would block or never end
        raise error(f"{kind} is not a regular file", subject=str(p), hint=remedy)
    try:
        text = p.read_bytes().decode("utf-8")
    except OSError as exc:
        why = exc.strerror or exc.__class__.__name__
        raise error(f"{kind} cannot be read ({why})", subject=str(p), hint=remedy) from None
    except UnicodeDecodeError as exc:
        raise error(
            f"{kind} is not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start})",
            subject=str(p),
            hint=remedy,
        ) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(
            f"{kind} is not valid JSON (line {exc.lineno} column {exc.colno})",
            subject=str(p),
            hint=remedy,
        ) from None
    except RecursionError:
        raise error(
            f"{kind} is not valid JSON (nested too deeply)", subject=str(p), hint=remedy
        ) from None
    except ValueError as exc:  # an integer too long to convert
        raise error(f"{kind} is not valid JSON ({exc})", subject=str(p), hint=remedy) from None


def read_versioned_json(
    path: str | Path,
    *,
    version: int,
    error: type[OnboardError],
    kind: str,
    remedy: str,
    also_reads: Collection[int] = (),
) -> dict[str, Any]:
    """The JSON object at ``path`` if it is readable JSON (:func:`read_json`) and a
    versioned document of this kind (:func:`versioned_document`)."""
    doc = read_json(path, error=error, kind=kind, remedy=remedy)
    return versioned_document(
        doc,
        source=str(path),
        version=version,
        error=error,
        kind=kind,
        remedy=remedy,
        also_reads=also_reads,
    )


def versioned_document(
    doc: Any,
    *,
    source: str,
    version: int,
    error: type[OnboardError],
    kind: str,
    remedy: str,
    also_reads: Collection[int] = (),
) -> dict[str, Any]:
    """``doc`` if it is a JSON object with ``format_version`` ``version`` (or one of
    ``also_reads``, older versions the caller still reads); ``error`` naming ``source``
    otherwise.

    A JSON object without ``format_version`` is "not a {kind}" (another document: an
    experience memory given as a plan says so), not a version mismatch.
    """
    if not isinstance(doc, dict):
        raise error(
            f"not a {kind}: a JSON {_json_kind(doc)}, not an object", subject=source, hint=remedy
        )
    if "format_version" not in doc:
        other = doc.get("format")
        what = f"a {other!r} document" if isinstance(other, str) else "it has no format_version"
        raise error(f"not a {kind} ({what})", subject=source, hint=remedy)
    found = doc["format_version"]
    readable = sorted({version, *also_reads})
    # bool is an int in Python: `true` must not pass for version 1.
    if isinstance(found, bool) or not isinstance(found, int) or found not in readable:
        reads = " and ".join(map(str, readable))
        shown = repr(found) if len(repr(found)) <= 40 else repr(found)[:37] + "..."
        raise error(
            f"{kind} format version {shown}, this onboard reads {reads}",
            subject=source,
            hint=remedy,
        )
    return doc


def _json_kind(value: object) -> str:
    if isinstance(value, list):
        return "list"
    if isinstance(value, str):
        return "string"
    if isinstance(value, bool) or value is None:
        return "literal"
    return "number"


def json_type(value: object) -> str:
    """The JSON name of a value's type, for messages ("a number", "an object", ...)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int | float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list | tuple):
        return "a list"
    return "an object" if isinstance(value, dict) else type(value).__name__


def finite_number(v: object) -> bool:
    """A JSON number that is finite as a float (not a boolean, not an overflowing int)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:  # an int beyond the range of a float
        return False


def count_in(v: object, lo: int, hi: int) -> bool:
    """An integer (not a boolean) in [lo, hi]."""
    return isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi
