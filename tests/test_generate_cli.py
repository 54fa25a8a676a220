"""``sim-hw scenarios --generate N --seed K --out DIR``: determinism, scene i independent
of N, and the inputs it refuses (before it draws anything)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from sim_hw.families import FAMILY_FILE, generate_family

SEED = 7


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_a_seed_gives_byte_identical_scenes_whatever_the_process_the_size_and_the_workers(
    tmp_path, run_process
):
    # One scene in another process with one worker; two here, with two workers.
    a, b = tmp_path / "a", tmp_path / "b"
    argv = ["-m", "sim_hw", "scenarios", "--generate", "1", "--seed", str(SEED), "--out", a]
    result = run_process([sys.executable, *argv], timeout_s=120)
    assert result.returncode == 0, result.stderr
    generate_family(2, SEED, b, workers=2)
    fa, fb = _files(a), _files(b)
    assert len(fa) == 1 * 3 + 1 and len(fb) == 2 * 3 + 1
    shared = [n for n in fa if n != FAMILY_FILE]
    assert all(fa[n] == fb[n] for n in shared)
    ia, ib = json.loads(fa[FAMILY_FILE]), json.loads(fb[FAMILY_FILE])
    assert ia["scenes"] == ib["scenes"][:1]
    assert (ia["count"], ib["count"]) == (1, 2)
    assert ib["scenes"][1]["seed"] == [SEED, 1]


def test_force_replaces_the_family_in_a_folder_and_keeps_other_files(tmp_path, cli):
    out = tmp_path / "fam"
    out.mkdir()
    (out / "notes.txt").write_text("mine\n")
    stale = {"scenes": [{"file": "old.json", "perturbed": {"file": "old-p.json"},
                         "lookalike": {"file": "old-l.json"}}]}  # fmt: skip
    (out / FAMILY_FILE).write_text(json.dumps(stale))
    for name in ("old.json", "old-p.json", "old-l.json"):
        (out / name).write_text("{}")
    refused = cli("sim-hw", "scenarios", "--generate", "1", "--out", str(out))
    assert refused.returncode == 2 and "not empty" in refused.stderr and "--force" in refused.stderr
    done = cli("sim-hw", "scenarios", "--generate", "1", "--out", str(out), "--force", "--json")
    assert done.returncode == 0, done.stderr
    index = json.loads(done.stdout)
    names = {index["scenes"][0][k] for k in ("file",)} | {
        index["scenes"][0][t]["file"] for t in ("perturbed", "lookalike")
    }
    assert sorted(p.name for p in out.iterdir()) == sorted([*names, FAMILY_FILE, "notes.txt"])
    assert (out / "notes.txt").read_text() == "mine\n"


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--generate", "0", "--out", "{d}"], ["--generate", "0"]),
        (["--generate", "-3", "--out", "{d}"], ["--generate", "-3"]),
        (["--generate", "100001", "--out", "{d}"], ["--generate", "10000"]),
        (["--generate", "2"], ["--out"]),
        (["--generate", "2", "--seed", "-1", "--out", "{d}"], ["--seed", "-1"]),
        (["--generate", "2", "--workers", "0", "--out", "{d}"], ["--workers"]),
        (["--generate", "2", "--out", "{d}", "one-box"], ["NAME"]),
        (["--generate", "2", "--out", "{d}", "--export", "{d}"], ["--export"]),
        (["--seed", "3"], ["--seed", "--generate"]),
        (["--out", "{d}"], ["--out", "--generate"]),
        (["--generate", "2", "--out", "{f}"], ["is a file"]),
        (["--generate", "2", "--out", "{full}"], ["not empty", "--force"]),
    ],
)
def test_bad_inputs_are_refused_with_the_flag_named_and_nothing_written(tmp_path, cli, argv, words):
    (tmp_path / "a-file").write_text("x")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x.json").write_text("{}")
    before = sorted(p.name for p in tmp_path.rglob("*"))
    paths = {
        "d": str(tmp_path / "new"),
        "f": str(tmp_path / "a-file"),
        "full": str(tmp_path / "full"),
    }
    result = cli("sim-hw", "scenarios", *(a.format(**paths) for a in argv))
    assert result.returncode == 2, result.stderr
    assert result.stderr.count("\n") == 1  # one line, no traceback
    for w in words:
        assert w in result.stderr
    assert sorted(p.name for p in tmp_path.rglob("*")) == before


def test_the_suite_listing_and_export_still_work_beside_generate(tmp_path, cli):
    listed = cli("sim-hw", "scenarios", "--json")
    assert listed.returncode == 0 and len(json.loads(listed.stdout)) == 9
    out = tmp_path / "suite"
    exported = cli("sim-hw", "scenarios", "--export", str(out))
    assert exported.returncode == 0 and len(list(out.glob("*.json"))) == 9
