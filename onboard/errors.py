"""One error hierarchy for the whole product.

Every error a user can meet says what was wrong, with which input, and what to do.
Each exception builds its message from structured fields so that callers (a dataset
run, the daemon) can record the fields instead of parsing the text.
"""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "ObjectLoadError",
    "OnboardError",
    "OutputError",
]


class OnboardError(Exception):
    """Root of every error raised on purpose by onboard and sim_hw."""

    def __init__(self, what: str, *, subject: str = "", hint: str = "") -> None:
        self.what = what
        self.subject = subject
        self.hint = hint
        parts = [f"{subject}: {what}" if subject else what]
        if hint:
            parts.append(hint)
        super().__init__(" — ".join(parts))


class ConfigError(OnboardError):
    """A command-line argument or configuration value is invalid."""


class ObjectLoadError(OnboardError):
    """An object of the catalogue (or a user mesh) cannot be built: bad file, bad mesh,
    volume not computable, too large for the arena."""


class OutputError(OnboardError):
    """An output location cannot be created or written."""
