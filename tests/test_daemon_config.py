"""The daemon's configuration (:mod:`onboard.daemon.config`): one TOML file, every field
checked, ``--set`` overrides.

The defaults; a file setting every field; every unknown key, wrong type and
out-of-range value refused with the file (or ``--set``) and the ``table.key`` named;
overrides in TOML syntax or as bare words; ``onboard run --check`` and ``--config`` at
the command line; and the documented example ``systemd/onboard.toml``, which must name
every field with its default.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path
from typing import Any

import pytest

from onboard.daemon.config import (
    DaemonConfig,
    DaemonConfigError,
    SwarmConfig,
    config_from_dict,
    load_config,
)
from onboard.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "systemd" / "onboard.toml"

FULL = """\
[robot]
id = "epuck-07"
variant = "epuck2"

[models]
dir = "/opt/models"
seed_experience = "/opt/models/seed.json"

[state]
dir = "/var/lib/onboard/epuck-07"

[world]
scenario = "one-box"
sensing_range_m = 0.8

[zenoh]
mode = "client"
listen = ["tcp/0.0.0.0:7448"]
connect = ["tls/router.local:7447", "tcp/10.0.0.2:7447"]
user = "epuck-07"
password_file = "/etc/onboard/epuck-07.password"

[zenoh.tls]
root_ca_certificate = "/etc/onboard/ca.pem"
listen_certificate = "/etc/onboard/listen.pem"
listen_private_key = "/etc/onboard/listen.key"
connect_certificate = "/etc/onboard/connect.pem"
connect_private_key = "/etc/onboard/connect.key"
enable_mtls = true

[clock]
source = "system"

[planning]
algo = "uct"
budget_s = 0.5
iterations = 200
seed = 11
budget_m = 2.5
min_recall_q = 0.75
stop_on_goal = false
remember = false
max_memories = 250

[execution]
closed_loop = false
replan_distance_m = 0.05
replan_yaw_deg = 30
max_replans = 2
settle_s = 0.0

[recording]
enabled = false
dir = "/var/log/onboard"
max_bytes = 2097152
max_duration_s = 60
chunk_bytes = 4096
rejections_per_key_s = 7

[wire]
max_future_s = 0.25
max_age_s = 2.0
max_rate_per_key_s = 50.0

[swarm]
members = ["epuck-07", "epuck-08", "epuck-09"]
lease_s = 2.0
heartbeat_s = 0.5
"""


def _write(tmp_path: Path, text: str, name: str = "onboard.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _refused(path: Path | None, text: str | None = None, overrides: tuple[str, ...] = ()) -> str:
    """The message of the DaemonConfigError the file (``text`` written to ``path``) and
    the overrides give; the test fails if they load."""
    if text is not None:
        assert path is not None
        path.write_text(text)
    with pytest.raises(DaemonConfigError) as info:
        load_config(path, overrides)
    return str(info.value)


def _fields(cls: Any, prefix: str = "") -> list[str]:
    """Every ``table.key`` of a configuration dataclass, nested tables included."""
    out = []
    for f in dataclasses.fields(cls):
        default = getattr(cls(), f.name)
        where = f"{prefix}.{f.name}" if prefix else f.name
        if dataclasses.is_dataclass(default):
            out += _fields(type(default), where)
        else:
            out.append(where)
    return out


def _value(config: DaemonConfig, where: str) -> Any:
    value: Any = config
    for part in where.split("."):
        value = getattr(value, part)
    return value


ALL_FIELDS = _fields(DaemonConfig)


# --- defaults and a full file ------------------------------------------------------------


def test_no_file_and_an_empty_file_give_the_documented_defaults(tmp_path, monkeypatch):
    monkeypatch.delenv("ONBOARD_STATE_DIR", raising=False)
    config = load_config(None)
    assert config == DaemonConfig() == load_config(_write(tmp_path, ""))
    assert config.robot.id == "epuck-01" and config.robot.variant == "epuck1"
    assert config.world.scenario == "two-boxes" and config.world.sensing_range_m == 0.6
    assert config.zenoh.mode == "peer" and config.zenoh.listen == ()
    assert config.zenoh.connect == ("tcp/127.0.0.1:7447",)
    assert config.zenoh.tls.enable_mtls is False and config.zenoh.password_file == ""
    assert config.clock.source == "sim"
    p = config.planning
    assert (p.algo, p.budget_s, p.iterations, p.seed, p.budget_m) == ("ebtts", 2.0, 0, 0, 3.0)
    assert (p.min_recall_q, p.stop_on_goal, p.remember) == (0.6, True, True)
    e = config.execution
    assert (e.closed_loop, e.replan_distance_m, e.replan_yaw_deg) == (True, 0.03, 20.0)
    assert (e.max_replans, e.settle_s) == (6, 0.6)
    r = config.recording
    assert (r.enabled, r.dir, r.max_bytes, r.max_duration_s, r.chunk_bytes) == (
        True,
        "",
        64 * 1024 * 1024,
        3600.0,
        65536,
    )
    assert (config.wire.max_future_s, config.wire.max_age_s) == (1.0, 5.0)
    # The folders: ./state/<id> unless $ONBOARD_STATE_DIR or state.dir says otherwise.
    assert config.state_dir == Path("state") / "epuck-01"
    assert config.recording_dir == Path("state") / "epuck-01" / "recordings"
    assert config.experience_path == Path("state") / "epuck-01" / "experience.json"
    monkeypatch.setenv("ONBOARD_STATE_DIR", str(tmp_path / "var"))
    assert load_config(None).state_dir == tmp_path / "var"
    assert load_config(None, ["state.dir=/srv/x"]).state_dir == Path("/srv/x")


def test_a_file_setting_every_field_is_read_exactly(tmp_path):
    config = load_config(_write(tmp_path, FULL))
    doc = tomllib.loads(FULL)
    for where in ALL_FIELDS:
        table, *rest = where.split(".")
        expected: Any = doc[table]
        for part in rest:
            expected = expected[part]
        got = _value(config, where)
        if isinstance(expected, list):
            assert got == tuple(expected), where
        else:
            assert got == expected and type(got) is type(_value(DaemonConfig(), where)), where
    # Whole numbers of a float field are floats; the folders follow state.dir.
    assert config.execution.replan_yaw_deg == 30.0
    assert isinstance(config.recording.max_duration_s, float)
    assert config.recording_dir == Path("/var/log/onboard")
    assert config.experience_path == Path("/var/lib/onboard/epuck-07/experience.json")


def test_to_dict_gives_back_the_configuration_it_was_made_from(tmp_path):
    config = load_config(_write(tmp_path, FULL))
    doc = config.to_dict()
    assert json.loads(json.dumps(doc)) == doc  # plain JSON: what a recording keeps
    assert config_from_dict(doc, source="recording") == config
    assert config_from_dict(DaemonConfig().to_dict(), source="x") == DaemonConfig()


# --- refusals ----------------------------------------------------------------------------


def test_a_heartbeat_slower_than_a_third_of_the_lease_is_refused_naming_both(tmp_path):
    message = _refused(tmp_path / "onboard.toml", "[swarm]\nlease_s = 1.0\nheartbeat_s = 0.5\n")
    assert "swarm.heartbeat_s" in message and "swarm.lease_s" in message


def test_a_swarm_of_fewer_than_two_has_no_election():
    assert SwarmConfig().peers_of("epuck-01") == ()
    assert SwarmConfig(("epuck-01",)).peers_of("epuck-01") == ()
    assert SwarmConfig(("epuck-02",)).peers_of("epuck-01") == ("epuck-01", "epuck-02")


@pytest.mark.parametrize(
    ("text", "where"),
    [
        ("[robots]\nid = 'epuck-01'\n", "unknown key robots"),
        ("colour = 'red'\n", "unknown key colour"),
        ("[planning]\nbudget = 1.0\n", "unknown key planning.budget"),
        ("[execution]\nreplan_distance = 0.1\n", "unknown key execution.replan_distance"),
        ("[zenoh.tls]\nenable_mtl = true\n", "unknown key zenoh.tls.enable_mtl"),
        ("[zenoh.tls.extra]\nx = 1\n", "unknown key zenoh.tls.extra"),
        ("[recording]\nenabled = true\nrotate = 3\n", "unknown key recording.rotate"),
    ],
)
def test_an_unknown_key_is_refused_naming_the_file_and_the_key(tmp_path, text, where):
    path = tmp_path / "onboard.toml"
    message = _refused(path, text)
    assert message.startswith(f"{path}: {where}"), message
    table = where.removeprefix("unknown key ").rpartition(".")[0] or "top-level"
    assert f"{table} keys:" in message  # the hint lists the keys the table does have


def test_the_hint_of_an_unknown_key_lists_the_keys_of_its_table(tmp_path):
    message = _refused(tmp_path / "c.toml", "[wire]\nmax_futur_s = 1\n")
    assert message.endswith("wire keys: max_age_s, max_future_s, max_rate_per_key_s"), message
    message = _refused(tmp_path / "c.toml", "[zenoh.tls]\nca = ''\n")
    assert "zenoh.tls keys: connect_certificate, connect_private_key, enable_mtls" in message


@pytest.mark.parametrize(
    ("text", "where", "must"),
    [
        ("[robot]\nid = 7\n", "robot.id = 7", "must be a string"),
        ("[planning]\niterations = 1.5\n", "planning.iterations = 1.5", "must be an integer"),
        ("[planning]\nseed = true\n", "planning.seed = True", "must be an integer"),
        ("[planning]\nbudget_s = '2'\n", "planning.budget_s = '2'", "must be a number"),
        ("[planning]\nbudget_s = true\n", "planning.budget_s = True", "must be a number"),
        ("[planning]\nremember = 1\n", "planning.remember = 1", "must be true or false"),
        ("[zenoh.tls]\nenable_mtls = 'yes'\n", "zenoh.tls.enable_mtls = 'yes'", "true or false"),
        ("[zenoh]\nconnect = 'tcp/x:1'\n", "zenoh.connect = 'tcp/x:1'", "a list of strings"),
        ("[zenoh]\nlisten = [1, 2]\n", "zenoh.listen = [1, 2]", "must be a list of strings"),
        ("[recording]\nmax_bytes = 2e6\n", "recording.max_bytes = 2000000.0", "an integer"),
    ],
)
def test_a_value_of_the_wrong_type_is_refused_naming_the_key(tmp_path, text, where, must):
    path = tmp_path / "onboard.toml"
    message = _refused(path, text)
    assert message.startswith(f"{path}: {where}: "), message
    assert must in message


@pytest.mark.parametrize(
    ("text", "where", "must"),
    [
        ("[robot]\nid = 'Robot 1'\n", "robot.id", "an id matching"),
        ("[robot]\nid = ''\n", "robot.id", "an id matching"),
        ("[robot]\nvariant = 'epuck3'\n", "robot.variant", "epuck1 or epuck2"),
        ("[world]\nscenario = ''\n", "world.scenario", "a scenario name"),
        ("[world]\nsensing_range_m = 0\n", "world.sensing_range_m", "positive"),
        ("[zenoh]\nmode = 'router'\n", "zenoh.mode", "peer or client"),
        ("[clock]\nsource = 'wall'\n", "clock.source", "sim or system"),
        ("[planning]\nalgo = 'mcts'\n", "planning.algo", "ebtts or tts or uct"),
        ("[planning]\nbudget_s = 0\n", "planning.budget_s", "positive"),
        ("[planning]\nbudget_s = -1.0\n", "planning.budget_s", "positive"),
        ("[planning]\nbudget_s = nan\n", "planning.budget_s", "positive"),
        ("[planning]\nbudget_s = inf\n", "planning.budget_s", "positive"),
        ("[planning]\niterations = -1\n", "planning.iterations", "a count from 0"),
        ("[planning]\nseed = -1\n", "planning.seed", "[0, 2**32)"),
        ("[planning]\nseed = 4294967296\n", "planning.seed", "[0, 2**32)"),
        ("[planning]\nbudget_m = 0.0\n", "planning.budget_m", "positive"),
        ("[planning]\nmin_recall_q = 1.5\n", "planning.min_recall_q", "[0, 1]"),
        ("[planning]\nmin_recall_q = -0.1\n", "planning.min_recall_q", "[0, 1]"),
        ("[execution]\nreplan_distance_m = 0\n", "execution.replan_distance_m", "positive"),
        ("[execution]\nreplan_yaw_deg = -5\n", "execution.replan_yaw_deg", "positive"),
        ("[execution]\nmax_replans = 101\n", "execution.max_replans", "0 to 100"),
        ("[execution]\nmax_replans = -1\n", "execution.max_replans", "0 to 100"),
        ("[execution]\nsettle_s = 11\n", "execution.settle_s", "0 to 10 seconds"),
        ("[execution]\nsettle_s = -0.1\n", "execution.settle_s", "0 to 10 seconds"),
        ("[recording]\nmax_bytes = 1000\n", "recording.max_bytes", "at least 1 MiB"),
        ("[recording]\nmax_duration_s = 0.5\n", "recording.max_duration_s", "at least 1 s"),
        ("[recording]\nchunk_bytes = 100\n", "recording.chunk_bytes", "1 KiB to 64 MiB"),
        ("[wire]\nmax_future_s = 0\n", "wire.max_future_s", "positive"),
        ("[wire]\nmax_age_s = -inf\n", "wire.max_age_s", "positive"),
    ],
)
def test_a_value_out_of_range_is_refused_naming_the_key_and_the_range(tmp_path, text, where, must):
    path = tmp_path / "onboard.toml"
    message = _refused(path, text)
    assert message.startswith(f"{path}: {where} = "), message
    assert f"must be {must}" in message or must in message, message


def test_the_edges_of_every_range_are_accepted(tmp_path):
    config = load_config(
        None,
        [
            "planning.seed=4294967295",
            "planning.iterations=0",
            "planning.min_recall_q=0",
            "execution.max_replans=0",
            "execution.settle_s=10",
            "execution.max_replans=100",
            "recording.max_bytes=1048576",
            "recording.chunk_bytes=1024",
            "recording.max_duration_s=1",
            "robot.id=a",
            "robot.id=" + "a" * 32,
        ],
    )
    assert config.planning.seed == 2**32 - 1 and config.execution.max_replans == 100
    assert config.robot.id == "a" * 32
    message = _refused(None, overrides=("robot.id=" + "a" * 33,))
    assert message.startswith("--set: robot.id = "), message


def test_a_table_given_a_value_or_a_value_given_a_table_is_refused(tmp_path):
    path = tmp_path / "onboard.toml"
    assert _refused(path, "planning = 3\n").startswith(f"{path}: planning must be a table")
    assert _refused(path, "[zenoh]\ntls = 'on'\n").startswith(f"{path}: zenoh.tls must be a table")
    assert _refused(path, "[robot.id]\nx = 1\n").startswith(f"{path}: robot.id = {{'x': 1}}: ")


def test_a_file_that_is_not_toml_or_not_text_or_missing_is_named(tmp_path):
    path = tmp_path / "onboard.toml"
    message = _refused(path, "[planning\nseed = 1\n")
    assert message.startswith(f"{path}: not valid TOML"), message
    path.write_bytes(b"[robot]\nid = '\xff\xfe'\n")
    assert _refused(path).startswith(f"{path}: the configuration is not UTF-8 text")
    missing = tmp_path / "missing.toml"
    assert _refused(missing).startswith(f"{missing}: the configuration file does not exist")
    assert _refused(tmp_path).startswith(f"{tmp_path}: the configuration file is a folder")


def test_a_configuration_error_is_a_config_error_with_subject_and_hint(tmp_path):
    with pytest.raises(ConfigError) as info:
        load_config(_write(tmp_path, "[planning]\nseed = 'x'\n"))
    assert isinstance(info.value, DaemonConfigError)
    assert info.value.subject == str(tmp_path / "onboard.toml")
    assert "planning.seed" in info.value.what and info.value.hint


# --- overrides ---------------------------------------------------------------------------


def test_overrides_take_toml_values_and_bare_words(tmp_path):
    config = load_config(
        None,
        [
            "planning.budget_s=1.5",  # a float
            "planning.budget_m=2",  # an integer where a float goes
            "planning.seed=3",  # an integer
            "planning.stop_on_goal=false",  # a boolean
            'world.scenario="one-box"',  # a TOML string
            "robot.id=epuck-02",  # a bare word is a string
            "robot.variant = epuck2",  # spaces around the = and the value
            'zenoh.connect=["tcp/127.0.0.1:9", "tcp/127.0.0.1:10"]',  # a list
            "zenoh.listen=[]",
            "zenoh.tls.enable_mtls=true",  # a nested table
            "models.dir=/opt/models with spaces",  # a bare word with spaces
        ],
    )
    assert config.planning.budget_s == 1.5
    assert config.planning.budget_m == 2.0 and isinstance(config.planning.budget_m, float)
    assert config.planning.seed == 3 and config.planning.stop_on_goal is False
    assert config.world.scenario == "one-box"
    assert config.robot.id == "epuck-02" and config.robot.variant == "epuck2"
    assert config.zenoh.connect == ("tcp/127.0.0.1:9", "tcp/127.0.0.1:10")
    assert config.zenoh.listen == () and config.zenoh.tls.enable_mtls is True
    assert config.models.dir == "/opt/models with spaces"


def test_overrides_apply_over_the_file_and_the_last_one_wins(tmp_path):
    path = _write(tmp_path, FULL)
    config = load_config(path, ["planning.seed=99", "planning.seed=100", "robot.id=epuck-09"])
    assert config.planning.seed == 100 and config.robot.id == "epuck-09"
    assert config.planning.algo == "uct"  # the rest from the file
    message = _refused(path, overrides=("planning.seed=-4",))
    assert message.startswith(f"{path} with --set: planning.seed = -4: "), message


@pytest.mark.parametrize(
    ("override", "start"),
    [
        ("planning.seed", "--set: 'planning.seed' is not TABLE.KEY=VALUE"),
        ("=3", "--set: '=3' is not TABLE.KEY=VALUE"),
        ("planning..seed=3", "--set: 'planning..seed=3' is not TABLE.KEY=VALUE"),
        (".seed=3", "--set: '.seed=3' is not TABLE.KEY=VALUE"),
        ("planning.budgett_s=1", "--set: unknown key planning.budgett_s"),
        ("robots.id=epuck-01", "--set: unknown key robots"),
        ("zenoh.tls.ca=x", "--set: unknown key zenoh.tls.ca"),
        ("planning.seed=abc", "--set: planning.seed = 'abc': must be an integer"),
        ("planning.budget_s=fast", "--set: planning.budget_s = 'fast': must be a number"),
        ("planning.budget_s=0", "--set: planning.budget_s = 0: must be a positive"),
        ("zenoh.connect=tcp/127.0.0.1:9", "--set: zenoh.connect = 'tcp/127.0.0.1:9': must be"),
        ("planning=3", "--set: planning must be a table"),
    ],
)
def test_a_bad_override_is_refused_naming_set_and_the_key(override, start):
    message = _refused(None, overrides=(override,))
    assert message.startswith(start), message


def test_an_override_below_a_value_is_refused():
    message = _refused(None, overrides=("robot.id=epuck-01", "robot.id.x=1"))
    assert message.startswith("--set: robot.id.x: id is not a table"), message


# --- the command line --------------------------------------------------------------------


def test_run_check_prints_the_resolved_configuration_as_json(cli, tmp_path):
    path = _write(tmp_path, "[planning]\nseed = 4\n[zenoh]\nlisten = ['tcp/127.0.0.1:7448']\n")
    r = cli(
        "onboard",
        "run",
        "--config",
        str(path),
        "--set",
        "planning.budget_s=0.25",
        "--robot-id",
        "epuck-03",
        "--check",
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    expected = load_config(path, ["planning.budget_s=0.25", 'robot.id="epuck-03"'])
    assert doc == expected.to_dict()
    assert doc["planning"]["seed"] == 4 and doc["planning"]["budget_s"] == 0.25
    assert doc["robot"]["id"] == "epuck-03" and doc["zenoh"]["listen"] == ["tcp/127.0.0.1:7448"]
    r = cli("onboard", "run", "--check")
    assert r.returncode == 0 and json.loads(r.stdout) == DaemonConfig().to_dict()


def _one_line_error(r: Any, *needles: str) -> str:
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def test_run_with_a_missing_configuration_exits_2_with_one_line(cli, tmp_path):
    missing = tmp_path / "missing.toml"
    line = _one_line_error(cli("onboard", "run", "--config", str(missing)), str(missing))
    assert line.startswith("onboard: error: ") and "does not exist" in line


def test_run_with_a_bad_value_or_override_exits_2_with_one_line(cli, tmp_path):
    path = _write(tmp_path, "[planning]\nalgo = 'mcts'\n")
    _one_line_error(
        cli("onboard", "run", "--config", str(path), "--check"), str(path), "planning.algo"
    )
    _one_line_error(
        cli("onboard", "run", "--set", "wire.max_age=1", "--check"),
        "--set",
        "unknown key wire.max_age",
    )
    _one_line_error(cli("onboard", "run", "--robot-id", "Epuck 1", "--check"), "robot.id")


# --- the documented example --------------------------------------------------------------


def _keys(doc: dict[str, Any], prefix: str = "") -> list[str]:
    out = []
    for k, v in doc.items():
        where = f"{prefix}.{k}" if prefix else k
        out += _keys(v, where) if isinstance(v, dict) else [where]
    return out


def test_the_example_configuration_names_every_field_with_its_default():
    if not EXAMPLE.is_file():
        pytest.skip(f"{EXAMPLE.relative_to(REPO)} is not written yet")
    doc = tomllib.loads(EXAMPLE.read_text())
    assert sorted(_keys(doc)) == sorted(ALL_FIELDS)  # every field, and no other key
    config = load_config(EXAMPLE)
    assert config == DaemonConfig()  # "every field, with its default"
    for where in ALL_FIELDS:
        assert _value(config, where) == _value(DaemonConfig(), where), where


def test_the_field_table_of_the_config_module_documents_every_field():
    import onboard.daemon.config as module

    doc = module.__doc__ or ""
    for where in ALL_FIELDS:
        if where.startswith("zenoh.tls."):
            assert "zenoh.tls.*" in doc and where.rpartition(".")[2] in doc, where
        else:
            assert where in doc, where


def test_nan_is_never_a_valid_float_of_the_configuration():
    for where in ALL_FIELDS:
        if type(_value(DaemonConfig(), where)) is not float:
            continue
        with pytest.raises(DaemonConfigError) as info:
            load_config(None, [f"{where}=nan"])
        assert where in str(info.value), where
