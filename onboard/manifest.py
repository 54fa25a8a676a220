"""Versioned JSON documents: the one reader for what the product writes with a version.

Datasets (``manifest.json`` of ``sim-hw dataset``), recall models (``manifest.json`` of
``onboard recall fit``) and plans (``onboard plan --out``) are JSON objects carrying
``format_version``; reading one fails the same way everywhere — missing, not JSON,
another version — with an error that names the file and says how to make a good one.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from onboard.errors import OnboardError

__all__ = ["read_versioned_json"]


def read_versioned_json(
    path: str | Path, *, version: int, error: type[OnboardError], kind: str, remedy: str
) -> dict[str, Any]:
    """The JSON object at ``path`` if it exists, is a JSON object and has ``version``.

    ``kind`` names the document in the messages ("dataset manifest", "plan");
    ``remedy`` is the hint of every error.
    """
    p = Path(path)
    if not p.exists():
        raise error(f"missing {kind}", subject=str(p), hint=remedy)
    try:
        doc = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise error(
            f"{kind} is not valid JSON (line {exc.lineno} column {exc.colno})",
            subject=str(p),
            hint=remedy,
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(
            f"{kind} cannot be read ({exc.__class__.__name__})", subject=str(p), hint=remedy
        ) from None
    found = doc.get("format_version") if isinstance(doc, dict) else None
    if found != version:
        raise error(
            f"{kind} format version {found!r}, this onboard reads {version}",
            subject=str(p),
            hint=remedy,
        )
    return doc
