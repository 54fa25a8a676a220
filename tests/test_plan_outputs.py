"""`onboard plan`'s output paths are checked before the search (one line naming the flag
and the path), and the models folder it uses by default is the one it says it uses."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from onboard.paths import models_dir

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "models"


def _one_line_error(r, *needles: str) -> str:
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if "error:" in ln]
    assert len(lines) == 1, r.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


@pytest.fixture
def no_search(monkeypatch):
    """Planning fails the test: what is checked here must be checked before the search."""
    from onboard.obstruction.session import PlanningSession

    def searched(self, request):
        raise AssertionError("the search started before the outputs were checked")

    monkeypatch.setattr(PlanningSession, "plan", searched)


def _plan(cli, *args: str):
    return cli("onboard", "plan", "--scenario", "one-box", "--iterations", "1", *args)


@pytest.mark.parametrize("flag", ["--out", "--png", "--remember"])
def test_an_output_that_is_a_folder_is_refused_before_the_search(cli, tmp_path, no_search, flag):
    folder = tmp_path / "results"
    folder.mkdir()
    _one_line_error(_plan(cli, flag, str(folder)), flag, str(folder), "folder")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]  # no results.png
    assert list(folder.iterdir()) == []


@pytest.mark.parametrize("name", ["picture.txt", "picture", "picture.png.bak"])
def test_a_picture_not_named_png_is_refused_before_the_search(cli, tmp_path, no_search, name):
    line = _one_line_error(_plan(cli, "--png", str(tmp_path / name)), "--png", name)
    assert ".png" in line.split("—", 1)[1]  # the hint says what it writes
    assert list(tmp_path.iterdir()) == []


def test_a_picture_named_png_in_capitals_is_accepted(cli, tmp_path):
    r = _plan(cli, "--png", str(tmp_path / "PICTURE.PNG"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "PICTURE.PNG").stat().st_size > 0


@pytest.mark.parametrize("flag", ["--out", "--png", "--remember"])
def test_an_output_under_a_file_is_refused_before_the_search(cli, tmp_path, no_search, flag):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    target = blocker / "deeper" / "out.png"
    _one_line_error(_plan(cli, flag, str(target)), flag, str(target))
    assert blocker.read_text() == "x"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
@pytest.mark.parametrize("flag", ["--out", "--png", "--remember"])
def test_an_output_in_a_read_only_folder_is_refused_before_the_search(
    cli, tmp_path, no_search, flag
):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        _one_line_error(_plan(cli, flag, str(folder / "out.png")), flag, str(folder))
    finally:
        folder.chmod(0o755)


def test_the_plan_is_not_written_over_the_memory_it_remembers_into(cli, tmp_path, no_search):
    memory = tmp_path / "memory.json"
    memory.write_bytes((SHIPPED / "experience.json").read_bytes())
    line = _one_line_error(
        _plan(cli, "--out", str(memory), "--remember", str(memory)), "--out", str(memory)
    )
    assert "--remember" in line
    assert memory.read_bytes() == (SHIPPED / "experience.json").read_bytes()


def test_good_outputs_are_written(cli, tmp_path):
    out, png = tmp_path / "a" / "plan.json", tmp_path / "b" / "plan.png"
    r = _plan(cli, "--out", str(out), "--png", str(png))
    assert r.returncode == 0, r.stderr
    assert json.loads(out.read_text())["scenario"] == "one-box"
    assert png.stat().st_size > 0


# --------------------------------------------------------------------- models folder


def test_an_unrelated_models_folder_does_not_hide_the_shipped_suite(tmp_path, monkeypatch):
    monkeypatch.delenv("ONBOARD_MODELS", raising=False)
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "weights.bin").write_bytes(b"someone else's")
    monkeypatch.chdir(tmp_path)
    assert models_dir() == SHIPPED


@pytest.mark.parametrize("marker", ["manifest.json", "scenarios"])
def test_a_models_folder_of_onboards_own_is_taken_as_an_absolute_path(
    tmp_path, monkeypatch, marker
):
    monkeypatch.delenv("ONBOARD_MODELS", raising=False)
    here = tmp_path / "models"
    here.mkdir()
    if marker == "scenarios":
        (here / "scenarios").mkdir()
    else:
        (here / marker).write_text("{}")
    monkeypatch.chdir(tmp_path)
    assert models_dir() == here.resolve()
    assert models_dir().is_absolute()


def test_a_models_folder_with_a_recall_model_only_does_not_hide_the_shipped_suite(
    tmp_path, monkeypatch
):
    from onboard.paths import scenarios_dir

    monkeypatch.delenv("ONBOARD_MODELS", raising=False)
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "manifest.json").write_text("{}")  # `recall fit --out models`
    monkeypatch.chdir(tmp_path)
    assert models_dir() == (tmp_path / "models").resolve()
    assert scenarios_dir() == SHIPPED / "scenarios"


def test_the_models_help_says_where_it_looks(cli, monkeypatch):
    monkeypatch.chdir(REPO)
    r = cli("onboard", "plan", "--help")
    assert r.returncode == 0
    text = " ".join(r.stdout.split())
    assert "default models)" not in text
    for needle in ("ONBOARD_MODELS", "./models", "manifest.json", str(SHIPPED)):
        assert needle in text, (needle, text)


def test_the_missing_memory_hint_names_the_seed_memory_by_its_absolute_path(cli, tmp_path):
    r = _plan(cli, "--algo", "ebtts", "--memory", str(tmp_path / "none.json"))
    line = _one_line_error(r, str(tmp_path / "none.json"), "no such experience file")
    assert str(SHIPPED / "experience.json") in line


def test_an_output_path_in_a_symlink_loop_is_one_error_naming_it(tmp_path, cli):
    loop = tmp_path / "memory.json"
    loop.symlink_to(loop)  # resolves to itself: a loop
    r = cli("onboard", "plan", "--scenario", "one-box", "--iterations", "1",
            "--remember", str(loop), "--out", str(tmp_path / "plan.json"))  # fmt: skip
    assert r.returncode == 2 and "Traceback" not in r.stderr
    (line,) = [ln for ln in r.stderr.splitlines() if "error:" in ln]
    assert str(loop) in line
