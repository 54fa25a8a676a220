"""Where onboard finds its shipped artefacts (``models/``), whatever the working folder.

``models_dir()`` is, in order: ``$ONBOARD_MODELS`` if set (a deployment's own copy);
``./models`` if it exists (a checkout, or a service's working directory); the ``models/``
folder beside the installed package (an editable install run from elsewhere). Commands
take it as the default of their ``--models`` / ``--scenarios`` options, so
``onboard plan --scenario one-box`` works from any folder.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["models_dir", "scenarios_dir"]


def models_dir() -> Path:
    """The models folder to use by default (module docstring)."""
    env = os.environ.get("ONBOARD_MODELS")
    if env:
        return Path(env)
    here = Path("models")
    if here.is_dir():
        return here
    beside = Path(__file__).resolve().parent.parent / "models"
    return beside if beside.is_dir() else here


def scenarios_dir() -> Path:
    """The scenario suite's JSON files: ``scenarios/`` in :func:`models_dir`."""
    return models_dir() / "scenarios"
