"""pyproject.toml in the form current setuptools reads without a deprecation warning."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from packaging.requirements import Requirement  # pytest's own dependency
from packaging.version import Version

PYPROJECT_TOML = Path(__file__).resolve().parents[1] / "pyproject.toml"
PYPROJECT = tomllib.loads(PYPROJECT_TOML.read_text(encoding="utf-8"))


def test_the_license_is_an_spdx_expression_not_a_deprecated_table():
    license_ = PYPROJECT["project"]["license"]
    assert isinstance(license_, str) and re.fullmatch(r"[A-Za-z0-9.+-]+", license_), license_


def test_the_build_requires_a_setuptools_that_reads_spdx_licenses():
    # setuptools 77 is the first to accept `license = "MIT"` (PEP 639).
    setuptools = next(
        Requirement(r)
        for r in PYPROJECT["build-system"]["requires"]
        if Requirement(r).name == "setuptools"
    )
    assert not setuptools.specifier.contains(Version("76.9")), str(setuptools)
    assert setuptools.specifier.contains(Version("77.0"))
