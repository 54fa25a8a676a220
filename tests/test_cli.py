"""The ``sim-hw`` and ``onboard`` command lines: through ``main(argv)`` in process, and
as real processes (with timeouts) where the process is the point: the installed console
scripts and ``python -m``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from onboard.dataset import open_dataset

MODULES = {"onboard": "onboard", "sim-hw": "sim_hw"}


@pytest.mark.parametrize("program", sorted(MODULES))
def test_the_installed_console_script_runs_the_command_line(program, console_script, run_process):
    proc = run_process([console_script(program), "--help"], timeout_s=60.0)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f"usage: {program} ")


@pytest.mark.parametrize("program", sorted(MODULES))
def test_python_dash_m_runs_the_command_line(program, python_argv, run_process):
    proc = run_process([*python_argv, "-m", MODULES[program], "--help"], timeout_s=60.0)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f"usage: {program} ")


@pytest.mark.parametrize(
    "argv",
    [
        ["sim-hw", "--help"],
        ["sim-hw", "selftest", "--help"],
        ["sim-hw", "dataset", "--help"],
        ["onboard", "--help"],
        ["onboard", "bench", "--help"],
    ],
    ids=["sim-hw", "sim-hw selftest", "sim-hw dataset", "onboard", "onboard bench"],
)
def test_help_works_and_names_the_command(cli, argv):
    proc = cli(*argv)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("usage: " + " ".join(argv[:-1]) + " ")


def test_dataset_help_lists_the_sets(cli):
    out = cli("sim-hw", "dataset", "--help").stdout
    for name in ("primitive", "complex", "combined"):
        assert name in out


@pytest.mark.parametrize("variant", ["epuck1", "epuck2"])
def test_selftest_json_prints_one_document_with_every_measurement_ok(cli, variant):
    proc = cli("sim-hw", "selftest", "--json", "--variant", variant)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)  # exactly one JSON document, nothing else on stdout
    assert doc["ok"] is True
    assert doc["variant"] == variant
    assert doc["tolerance"] == 0.05
    names = {m["name"] for m in doc["measurements"]}
    assert {"distance_1s_max_speed", "spin_rate_in_place", "command_clamped_to_max"} <= names
    assert {"ir_ps0_at_5mm", "ir_ps2_at_20mm", "ir_ps5_at_50mm"} <= names
    bad = [m for m in doc["measurements"] if not m["ok"]]
    assert not bad


def test_dataset_with_an_unknown_set_exits_non_zero_naming_the_set(cli, tmp_path):
    out = tmp_path / "never"
    proc = cli("sim-hw", "dataset", "--set", "nope", "--out", str(out))
    assert proc.returncode != 0
    assert "nope" in proc.stderr
    assert proc.stdout == ""
    assert not out.exists()


def test_dataset_into_an_unwritable_folder_exits_2_naming_it(cli, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    out = blocker / "ds"
    proc = cli("sim-hw", "dataset", "--set", "primitive", "--objects", "1", "--out", str(out))
    assert proc.returncode == 2
    assert str(out) in proc.stderr


@pytest.mark.slow
def test_dataset_runs_the_full_120_run_protocol_on_one_object(cli, tmp_path):
    out = tmp_path / "one"
    argv = ["dataset", "--set", "primitive", "--objects", "1", "--no-csv"]
    proc = cli("sim-hw", *argv, "--quiet", "--json", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert (report["objects_done"], report["objects_total"], report["failures"]) == (1, 1, [])
    ds = open_dataset(out)
    assert ds.manifest["protocol"]["start_gap_m"] == 0.03
    log = ds.load("prim-box-0000")
    assert log.samples.shape == (120, 301, 2, 16)
    assert [g.run_index for g in log.geometry] == list(range(120))
    assert all(
        g.run_index == 20 * g.down_face + 5 * g.out_face + g.offset_index for g in log.geometry
    )
    assert not list(out.rglob("*.csv"))
    assert (out / "objects" / "prim-box-0000" / "protocol.mcap").stat().st_size > 0
    # prim-box-0000 is a 17 g box: the e-puck pushes it in most of the 120 runs.
    moved = np.hypot(*(log.samples[:, -1, 1, :2] - log.samples[:, 100, 1, :2]).T) > 0.01
    assert moved.mean() >= 0.8
