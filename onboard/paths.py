"""Where onboard finds its shipped artefacts (``models/``), whatever the working folder.

``models_dir()`` is, as an absolute path, the first of: ``$ONBOARD_MODELS`` if set (a
deployment's own copy); ``./models`` if it is an onboard models folder — it holds a
recall model's ``manifest.json`` or a ``scenarios/`` folder (a checkout, or a service's
working directory); the ``models/`` folder beside the installed package (an editable
install run from elsewhere). A ``./models`` folder of something else does not hide the
shipped one, and one with a recall model but no scenarios does not hide the shipped
suite (:func:`scenarios_dir`). Commands take them as the defaults of their ``--models``
/ ``--scenarios`` options, so ``onboard plan --scenario one-box`` works from any folder.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["MODELS_DIR_RULE", "is_models_dir", "models_dir", "scenarios_dir"]

# The rule of models_dir() as a command's help says it.
MODELS_DIR_RULE = (
    "$ONBOARD_MODELS if set, else ./models if it holds manifest.json or scenarios/, else "
    "the models folder shipped with onboard"
)


def is_models_dir(path: Path) -> bool:
    """Whether ``path`` is an onboard models folder (a recall model or a scenario suite)."""
    return (path / "manifest.json").is_file() or (path / "scenarios").is_dir()


_SHIPPED = Path(__file__).resolve().parent.parent / "models"


def models_dir() -> Path:
    """The models folder to use by default (module docstring)."""
    env = os.environ.get("ONBOARD_MODELS")
    if env:
        return Path(env).resolve()
    here = Path("models").resolve()
    for candidate in (here, _SHIPPED):
        if is_models_dir(candidate):
            return candidate
    # Neither is one: name the shipped place, where the error will say what is missing.
    return _SHIPPED if _SHIPPED.is_dir() else here


def scenarios_dir() -> Path:
    """The scenario suite's JSON files: ``scenarios/`` in :func:`models_dir`, or the
    shipped suite when that is a ``./models`` with a recall model only (one fitted with
    ``onboard recall fit --out models``); ``$ONBOARD_MODELS`` is taken as it is."""
    models = models_dir()
    if os.environ.get("ONBOARD_MODELS") or (models / "scenarios").is_dir():
        return models / "scenarios"
    shipped = _SHIPPED / "scenarios"
    return shipped if shipped.is_dir() else models / "scenarios"
