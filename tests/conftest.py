"""What the tests share: the two command lines run in process or as real processes, and
one Hypothesis profile.

``cli("onboard", "plan", ...)`` calls ``onboard.cli.main`` (or ``sim_hw.cli.main``) in
this process and returns its exit status and what it printed; argparse's exits
(``--help``, a bad option) come back as a status like a process's. Use it unless a real
process is the point of the test; then ``run_process`` runs a command with a timeout
(``python_argv`` and ``console_script`` build the start of its argv).

Every property test is derandomised: the profile below is loaded before any test module
is imported, so a test's own ``@settings(...)`` inherits it, and a test that sets
``derandomize=False`` is refused at collection.
"""

from __future__ import annotations

import importlib
import subprocess
import sys
import sysconfig
import threading
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import pytest
from hypothesis import settings

from onboard.transport.zenoh import free_loopback_port

REPO = Path(__file__).resolve().parents[1]

settings.register_profile("onboard", derandomize=True, deadline=None)
settings.load_profile("onboard")


class CliResult(NamedTuple):
    """A command's exit status and output, named as on ``subprocess.CompletedProcess``."""

    returncode: int
    stdout: str
    stderr: str


_MAINS = {"onboard": "onboard.cli", "sim-hw": "sim_hw.cli"}


def _exit_status(code: object) -> tuple[int, str]:
    """The status and the stderr text a process gets from ``SystemExit(code)``."""
    if code is None:
        return 0, ""
    if isinstance(code, int):
        return code, ""
    return 1, f"{code}\n"


@pytest.fixture
def cli(capfd: pytest.CaptureFixture[str]) -> Callable[..., CliResult]:
    """``cli(program, *argv)``: run ``onboard`` or ``sim-hw`` in this process.

    Output is captured at the file descriptors, so whatever a C extension prints during
    the call is in ``stdout`` too. An exception ``main`` does not handle propagates (a
    real process would print its traceback and exit 1).
    """

    def run(program: str, *argv: str) -> CliResult:
        main = importlib.import_module(_MAINS[program]).main
        capfd.readouterr()  # drop what the test printed before
        extra = ""
        try:
            status = main(list(argv))
        except SystemExit as exc:
            status, extra = _exit_status(exc.code)
        out, err = capfd.readouterr()
        return CliResult(int(status or 0), out, err + extra)

    return run


def _run_process(
    argv: Sequence[str | Path],
    *,
    timeout_s: float = 120.0,
    cwd: str | Path | None = None,
    env: Mapping[str, str] | None = None,
) -> CliResult:
    proc = subprocess.run(
        [str(a) for a in argv],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        cwd=cwd,
        env=None if env is None else dict(env),
        check=False,
    )
    return CliResult(proc.returncode, proc.stdout, proc.stderr)


@pytest.fixture
def run_process() -> Callable[..., CliResult]:
    """``run_process(argv, timeout_s=120, cwd=None, env=None)``: a real process, waited
    for with a timeout (``subprocess.TimeoutExpired`` fails the test)."""
    return _run_process


@pytest.fixture
def python_argv() -> list[str]:
    """The argv prefix that starts this test run's interpreter."""
    return [sys.executable]


@pytest.fixture
def console_script() -> Callable[[str], Path]:
    """``console_script(name)``: the installed script of that name (the test fails if
    the package's console scripts are not installed beside this interpreter)."""

    def find(name: str) -> Path:
        for folder in (Path(sysconfig.get_path("scripts")), Path(sys.executable).parent):
            if (folder / name).exists():
                return folder / name
        raise AssertionError(f"no console script {name!r}: run `pip install -e '.[dev]'`")

    return find


class PipeLines(threading.Thread):
    """A child's text pipe read line by line; ``seen`` is set when a line holds
    ``marker``, or when the pipe closes (the process is gone)."""

    def __init__(self, pipe: Any, marker: str) -> None:
        super().__init__(daemon=True)
        self.pipe, self.marker = pipe, marker
        self.lines: list[str] = []
        self.seen = threading.Event()
        self.start()

    def run(self) -> None:
        for line in self.pipe:
            self.lines.append(line)
            if self.marker in line:
                self.seen.set()
        self.seen.set()


def _start_sim_hw_serve(
    command: Sequence[str | Path], args: Sequence[str], *, timeout_s: float = 60.0
) -> tuple[subprocess.Popen, PipeLines, int]:
    argv_head = [str(a) for a in command]
    for _ in range(3):
        port = free_loopback_port()
        argv = [*argv_head, "serve", *args, "--listen", f"tcp/127.0.0.1:{port}"]
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        err = PipeLines(proc.stderr, "sim-hw serve:")
        assert err.seen.wait(timeout_s), "sim-hw serve did not start"
        if proc.poll() is None:
            return proc, err, port
        proc.wait()
        assert "in use" in "".join(err.lines), err.lines  # taken since it was free
    raise AssertionError("no free port in 3 tries")


@pytest.fixture
def sim_hw_serve() -> Callable[..., tuple[subprocess.Popen, PipeLines, int]]:
    """``sim_hw_serve(command, args, timeout_s=60)``: ``COMMAND serve ARGS`` listening
    on a free loopback port, once it says it serves (a port taken between the probe and
    the bind is tried again); the process, its stderr lines and the port."""
    return _start_sim_hw_serve


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    random = [
        item.nodeid
        for item in items
        if getattr(getattr(item, "obj", None), "is_hypothesis_test", False)
        and not getattr(item.obj, "_hypothesis_internal_use_settings", settings()).derandomize
    ]
    if random:
        raise pytest.UsageError(
            "property tests must stay derandomised (tests/conftest.py): " + ", ".join(random)
        )
