"""How every command ends when the reader of its stdout goes away (``… --json | head -3``):
quietly, with status 141 (128 + SIGPIPE, what a shell reports for ``yes | head -1``), no
traceback and no "Exception ignored" at interpreter exit. Real processes, since the
point is a real pipe whose read end is closed."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

import pytest

from onboard.console import EXIT_STDOUT_CLOSED, run_command

# A command line whose one command prints far more than a pipe holds (64 KiB on Linux),
# so that the writer meets the closed pipe whatever the timing.
_DEMO = """
import argparse
from onboard.console import emit_json, run_command

def big(args):
    if args.json:
        emit_json({"rows": list(range(200_000))})
    else:
        for i in range(200_000):
            print(f"row {i}")
    return 0

parser = argparse.ArgumentParser(prog="demo")
parser.add_argument("--json", action="store_true")
parser.set_defaults(func=big)
raise SystemExit(run_command(parser))
"""


def _run_with_stdout_closed(argv: list[str], *, read_lines: int = 0) -> tuple[int, str]:
    """Run ``argv`` with stdout a pipe closed after ``read_lines`` lines (0: closed before
    the process starts); its exit status and stderr."""
    read_fd, write_fd = os.pipe()
    if not read_lines:
        os.close(read_fd)
    proc = subprocess.Popen(argv, stdout=write_fd, stderr=subprocess.PIPE)
    os.close(write_fd)
    if read_lines:
        with os.fdopen(read_fd, "rb") as reader:
            lines = [reader.readline() for _ in range(read_lines)]
        assert all(lines), lines
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err.decode(errors="replace")


def _assert_quiet_stop(status: int, stderr: str) -> None:
    assert status == EXIT_STDOUT_CLOSED == 141, (status, stderr)
    assert "Traceback" not in stderr and "Exception ignored" not in stderr, stderr
    assert "BrokenPipeError" not in stderr, stderr


@pytest.mark.parametrize("mode", [["--json"], []], ids=["emit_json", "print"])
@pytest.mark.parametrize("read_lines", [0, 3], ids=["closed-before", "head-3"])
def test_a_closed_stdout_ends_the_command_quietly_with_141(mode, read_lines):
    status, stderr = _run_with_stdout_closed(
        [sys.executable, "-c", _DEMO, *mode], read_lines=read_lines
    )
    _assert_quiet_stop(status, stderr)


def test_a_bench_piped_into_head_ends_quietly_with_141(console_script):
    argv = [str(console_script("onboard")), "bench", "puzzle", "--depth", "3", "--instances"]
    argv += ["1", "--iterations", "5", "--algorithms", "tts", "--json"]
    _assert_quiet_stop(*_run_with_stdout_closed(argv))


def test_a_broken_pipe_that_is_not_stdout_is_not_hidden():
    # stdout is fine (captured by pytest): some other pipe broke, a fault to show.
    def fails(args: argparse.Namespace) -> int:
        raise BrokenPipeError("a subprocess went away")

    parser = argparse.ArgumentParser(prog="demo")
    parser.set_defaults(func=fails)
    with pytest.raises(BrokenPipeError):
        run_command(parser, [])


def test_a_command_with_its_reader_still_there_prints_everything(python_argv, run_process):
    proc = run_process([*python_argv, "-c", _DEMO])
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[-1] == "row 199999"
