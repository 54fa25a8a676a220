"""The systemd deployment: the daemon's side of the notify protocol against a fake
``$NOTIFY_SOCKET``, and the unit files of systemd/ as systemd itself reads them.

The protocol tests bind the socket systemd would (a unix datagram socket, by path in
``tmp_path`` or abstract) and read the exact datagrams; every read waits on the socket
with a deadline. The unit tests run ``systemd-analyze``: ``verify`` exits 0 even when it
warns (an unknown key, a value it cannot parse), so any output at all fails the test;
``security --offline`` rates the hardening. Verify insists that ExecStart's program
exists, so it reads copies of the units that start this venv's console scripts. Without
``systemd-analyze`` (package systemd; .ci/run installs it) those tests are skipped.
"""

from __future__ import annotations

import logging
import os
import re
import select
import shutil
import socket
import subprocess
import threading
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from onboard.console import EXIT_USAGE
from onboard.daemon.systemd import Notifier

REPO = Path(__file__).resolve().parents[1]
UNITS = REPO / "systemd"
TIMEOUT_S = 10.0
LOGGER = "onboard.daemon.systemd"
SYSTEMD_ANALYZE = shutil.which("systemd-analyze")
needs_systemd_analyze = pytest.mark.skipif(
    SYSTEMD_ANALYZE is None,
    reason="systemd-analyze is not installed (Debian/Ubuntu package systemd; .ci/run installs it)",
)


class FakeSystemd:
    """The receiving end of a notify socket: what systemd would have been told."""

    def __init__(self, sock: socket.socket, name: str) -> None:
        self.sock = sock
        self.name = name  # the $NOTIFY_SOCKET value
        sock.settimeout(TIMEOUT_S)

    def next_datagram(self) -> str:
        return self.sock.recv(65536).decode()

    def nothing_waiting(self) -> bool:
        readable, _, _ = select.select([self.sock], [], [], 0)
        return not readable


@pytest.fixture
def path_socket(tmp_path: Path) -> Iterator[FakeSystemd]:
    path = tmp_path / "notify"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind(str(path))
        yield FakeSystemd(sock, str(path))


@pytest.fixture
def abstract_socket() -> Iterator[FakeSystemd]:
    name = f"onboard-test-{os.getpid()}-{uuid.uuid4().hex}"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind(b"\0" + name.encode())
        yield FakeSystemd(sock, "@" + name)


def _notifier(name: str, **env: str) -> Notifier:
    return Notifier.from_environment({"NOTIFY_SOCKET": name, **env})


# --- the notify protocol ---------------------------------------------------------------


@pytest.mark.parametrize("kind", ["path_socket", "abstract_socket"])
def test_each_message_is_one_datagram_of_the_protocol(kind, request):
    systemd = request.getfixturevalue(kind)
    with _notifier(systemd.name) as notifier:
        assert notifier.enabled
        notifier.ready(status="idle, waiting for sim/clock")
        assert systemd.next_datagram() == "READY=1\nSTATUS=idle, waiting for sim/clock"
        notifier.ready()
        assert systemd.next_datagram() == "READY=1"
        notifier.status("planning: 3 objects in the corridor")
        assert systemd.next_datagram() == "STATUS=planning: 3 objects in the corridor"
        notifier.watchdog()
        assert systemd.next_datagram() == "WATCHDOG=1"
        notifier.stopping()
        assert systemd.next_datagram() == "STOPPING=1"
    assert systemd.nothing_waiting()


def test_a_status_of_several_lines_is_sent_as_one_line(path_socket):
    with _notifier(path_socket.name) as notifier:
        notifier.status("failed:\nno plan within budget")
        assert path_socket.next_datagram() == "STATUS=failed: no plan within budget"
        notifier.ready(status="a\r\nb")
        assert path_socket.next_datagram() == "READY=1\nSTATUS=a b"


def test_the_watchdog_interval_is_half_the_period_and_due_follows_the_given_clock(path_socket):
    notifier = _notifier(path_socket.name, WATCHDOG_USEC="10000000")
    assert notifier.watchdog_interval_s == 5.0
    assert notifier.due(100.0)  # none sent yet
    notifier.watchdog(100.0)
    assert path_socket.next_datagram() == "WATCHDOG=1"
    assert not notifier.due(100.0)
    assert not notifier.due(104.999)
    assert notifier.due(105.0)
    assert notifier.due(99.0)  # a reading before the last one: send rather than miss
    notifier.watchdog(105.0)
    assert not notifier.due(109.0)
    notifier.close()


def test_the_watchdog_is_ours_when_watchdog_pid_is_unset_or_this_process(path_socket):
    mine = _notifier(path_socket.name, WATCHDOG_USEC="2000000", WATCHDOG_PID=str(os.getpid()))
    assert mine.watchdog_interval_s == 1.0
    unset = _notifier(path_socket.name, WATCHDOG_USEC="2000000")
    assert unset.watchdog_interval_s == 1.0
    explicit = Notifier.from_environment(
        {"NOTIFY_SOCKET": path_socket.name, "WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "42"},
        pid=42,
    )
    assert explicit.watchdog_interval_s == 1.0


def test_a_watchdog_meant_for_another_process_is_off(path_socket):
    notifier = _notifier(path_socket.name, WATCHDOG_USEC="2000000", WATCHDOG_PID="1")
    assert os.getpid() != 1
    assert notifier.watchdog_interval_s is None
    assert not notifier.due(0.0)
    assert not notifier.due(1e9)
    notifier.ready()  # the rest of the protocol is still ours
    assert path_socket.next_datagram() == "READY=1"
    notifier.close()


@pytest.mark.parametrize(
    "env",
    [{"WATCHDOG_USEC": "0"}, {"WATCHDOG_USEC": "ten"}, {"WATCHDOG_USEC": "-5"}, {}],
    ids=["zero", "not-a-number", "negative", "unset"],
)
def test_no_usable_watchdog_period_is_no_watchdog(path_socket, env):
    notifier = _notifier(path_socket.name, **env)
    assert notifier.watchdog_interval_s is None
    assert not notifier.due(123.0)


def test_a_watchdog_pid_that_is_not_a_number_turns_the_watchdog_off(path_socket, caplog):
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        notifier = _notifier(path_socket.name, WATCHDOG_USEC="2000000", WATCHDOG_PID="me")
    assert notifier.watchdog_interval_s is None
    assert "WATCHDOG_PID" in caplog.text


def test_the_process_environment_is_read_by_default(path_socket, monkeypatch):
    monkeypatch.setenv("NOTIFY_SOCKET", path_socket.name)
    monkeypatch.setenv("WATCHDOG_USEC", "4000000")
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    with Notifier.from_environment() as notifier:
        assert notifier.watchdog_interval_s == 2.0
        notifier.ready(status="idle")
        assert path_socket.next_datagram() == "READY=1\nSTATUS=idle"


def test_without_a_notify_socket_every_call_is_a_no_op(monkeypatch, caplog):
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")  # nothing to keep alive without a socket
    with caplog.at_level(logging.DEBUG, logger=LOGGER):
        for notifier in (Notifier.from_environment(), Notifier(None), Notifier("")):
            assert not notifier.enabled
            assert notifier.watchdog_interval_s is None
            assert not notifier.due(0.0)
            notifier.ready(status="idle")
            notifier.status("x")
            notifier.watchdog(1.0)
            notifier.stopping()
            notifier.close()
    assert caplog.records == []


def test_a_notify_socket_that_is_no_address_is_refused_with_a_warning(caplog):
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        notifier = Notifier.from_environment({"NOTIFY_SOCKET": "run/notify", "WATCHDOG_USEC": "1"})
        notifier.ready()
    assert not notifier.enabled
    assert notifier.watchdog_interval_s is None
    assert "NOTIFY_SOCKET='run/notify'" in caplog.text


def test_a_socket_that_vanished_is_logged_once_and_never_raises(tmp_path, caplog):
    path = tmp_path / "notify"
    receiver = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    receiver.bind(str(path))
    notifier = _notifier(str(path), WATCHDOG_USEC="2000000")
    notifier.ready()
    receiver.close()
    path.unlink()  # systemd went away
    with caplog.at_level(logging.INFO, logger=LOGGER):
        for i in range(5):
            notifier.watchdog(float(i))
            notifier.status(f"still here {i}")
        notifier.stopping()
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1, caplog.text
    assert str(path) in warnings[0].getMessage()

    caplog.clear()
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as back:  # systemd is back
        back.bind(str(path))
        back.settimeout(TIMEOUT_S)
        with caplog.at_level(logging.INFO, logger=LOGGER):
            notifier.watchdog(10.0)
        assert back.recv(65536) == b"WATCHDOG=1"
    assert [r.levelno for r in caplog.records] == [logging.INFO]
    notifier.close()


def test_a_full_socket_queue_drops_messages_instead_of_blocking(path_socket, caplog):
    notifier = _notifier(path_socket.name)
    sent = threading.Event()

    def flood() -> None:  # nobody reads: the receiver's queue fills up
        for _ in range(5000):
            notifier.status("x" * 512)
        sent.set()

    with caplog.at_level(logging.WARNING, logger=LOGGER):
        worker = threading.Thread(target=flood, daemon=True)
        worker.start()
        assert sent.wait(TIMEOUT_S), "a send blocked on the full queue"
    assert len(caplog.records) == 1, caplog.text
    assert path_socket.next_datagram() == "STATUS=" + "x" * 512
    notifier.close()


# --- the unit files --------------------------------------------------------------------

_UNITS = {"onboard@.service": "onboard", "sim-hw.service": "sim-hw"}


def _with_exec_start_of(unit: str, program: str, script: Path) -> str:
    """The unit's text with its ExecStart starting ``script`` instead of the
    /opt/onboard/bin one."""
    text = (UNITS / unit).read_text()
    installed = f"ExecStart=/opt/onboard/bin/{program} "
    assert text.count(installed) == 1, f"{unit} starts {installed!r} exactly once"
    return text.replace(installed, f"ExecStart={script} ")


def _analyze(*argv: str) -> subprocess.CompletedProcess[str]:
    assert SYSTEMD_ANALYZE is not None
    env = {**os.environ, "SYSTEMD_LOG_COLOR": "0", "SYSTEMD_PAGER": "", "LC_ALL": "C.UTF-8"}
    env.pop("SYSTEMD_LOG_LEVEL", None)  # warnings must be printed
    return subprocess.run(
        [SYSTEMD_ANALYZE, *argv],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
        check=False,
    )


@pytest.fixture
def unit_copies(tmp_path: Path, console_script: Callable[[str], Path]) -> Path:
    for unit, program in _UNITS.items():
        (tmp_path / unit).write_text(_with_exec_start_of(unit, program, console_script(program)))
    return tmp_path


@needs_systemd_analyze
def test_systemd_reads_both_units_without_a_word(unit_copies):
    proc = _analyze("verify", "--man=no", *(str(unit_copies / u) for u in _UNITS))
    assert (proc.returncode, proc.stdout, proc.stderr) == (0, "", "")


@needs_systemd_analyze
@pytest.mark.parametrize(
    ("change", "complaint"),
    [
        (("ProtectClock=yes", "ProtectClok=yes"), "Unknown key"),
        (("WatchdogSec=10", "WatchdogSec=ten"), "Failed to parse"),
    ],
    ids=["misspelt-key", "bad-value"],
)
def test_a_mistake_in_a_unit_is_output_although_verify_exits_0(unit_copies, change, complaint):
    unit = unit_copies / "onboard@.service"
    old, new = change
    assert unit.read_text().count(f"\n{old}\n") == 1
    unit.write_text(unit.read_text().replace(f"\n{old}\n", f"\n{new}\n"))
    proc = _analyze("verify", "--man=no", str(unit))
    assert complaint in proc.stdout + proc.stderr


def _setting(unit: str, key: str) -> list[str]:
    return re.findall(rf"^{key}=(.*)$", (UNITS / unit).read_text(), flags=re.MULTILINE)


def test_the_daemon_unit_runs_the_robots_configuration_and_never_restarts_a_bad_one():
    unit = "onboard@.service"
    assert _setting(unit, "ExecStart") == [
        "/opt/onboard/bin/onboard run --config /etc/onboard/%i.toml --robot-id %i"
    ]
    assert _setting(unit, "Type") == ["notify"]
    assert _setting(unit, "RestartPreventExitStatus") == [str(EXIT_USAGE)]
    assert _setting(unit, "Restart") == ["on-failure"]
    assert _setting(unit, "Environment")[0] == "ONBOARD_STATE_DIR=%S/onboard/%i"
    assert _setting(unit, "StateDirectory") == ["onboard/%i"]


# Exposure as `systemd-analyze security` rates it, in tenths (0 best, 100 worst); a
# change that weakens the hardening fails here (systemd/README.md has the figures).
_EXPOSURE = {"onboard@.service": 11, "sim-hw.service": 9}


@needs_systemd_analyze
@pytest.mark.parametrize("unit", sorted(_EXPOSURE))
def test_the_hardening_keeps_its_exposure_rating(unit):
    version = _analyze("--version").stdout.split()
    if int(version[1]) < 250:
        pytest.skip(f"systemd-analyze security --offline needs systemd 250, not {version[1]}")
    proc = _analyze(
        "security", "--offline=yes", f"--threshold={_EXPOSURE[unit]}", str(UNITS / unit)
    )
    found = re.search(r"Overall exposure level for \S+: (\d+\.\d)", proc.stdout)
    assert found, proc.stdout + proc.stderr
    assert round(float(found.group(1)) * 10) <= _EXPOSURE[unit], proc.stdout
    assert proc.returncode == 0, proc.stderr
