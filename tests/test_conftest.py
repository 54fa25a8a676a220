"""The shared test helpers of tests/conftest.py: the in-process command line and the
derandomised Hypothesis profile."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest_plugins = ["pytester"]

CONFTEST = Path(__file__).with_name("conftest.py")


def test_the_loaded_hypothesis_profile_is_derandomised_without_a_deadline():
    assert settings().derandomize is True
    assert settings().deadline is None
    assert settings().database is None  # so parallel workers share no example files


@settings(max_examples=5)
@given(st.integers())
def test_a_tests_own_settings_inherit_the_profile(_):
    pass


def test_the_inherited_settings_are_derandomised():
    used = test_a_tests_own_settings_inherit_the_profile._hypothesis_internal_use_settings
    assert used.max_examples == 5 and used.derandomize is True


def test_a_property_test_that_asks_for_random_examples_is_refused(pytester):
    shutil.copy(CONFTEST, pytester.path / "conftest.py")
    pytester.makepyfile(
        test_random="""
        from hypothesis import given, settings, strategies as st

        @settings(derandomize=False)
        @given(st.integers())
        def test_random(i):
            pass
        """
    )
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*must stay derandomised*test_random.py::test_random*"])


def test_cli_returns_the_exit_status_and_output_of_main(cli):
    r = cli("onboard", "--version")  # argparse prints the version and exits 0
    assert r.returncode == 0 and r.stdout.startswith("onboard ") and r.stderr == ""
    r = cli("sim-hw", "scenarios", "--no-such-option")  # argparse's error: exit status 2
    assert r.returncode == 2 and r.stdout == ""
    assert "unrecognized arguments: --no-such-option" in r.stderr
