"""What every command prints and how it fails: one JSON document on stdout, one line per
error on stderr.

Commands print human progress on stderr; with ``--json`` exactly one JSON document goes
to stdout (:func:`emit_json`). An error a user can meet (:class:`~onboard.errors.
OnboardError`) is one line, ``PROG: error: …`` naming the input and what to do, with
exit status 2, as argparse does for a bad option; an interrupt exits 130.
When the reader of stdout goes away (``onboard … --json | head -3``), the command stops
quietly with status 141, what a shell reports for a program ended by SIGPIPE (``yes |
head -1``): the reader chose to stop, so nothing is printed, and ``set -o pipefail``
still sees that the output was cut short.
Benchmarks and both command lines (``onboard``, ``sim-hw``) use this module, so that a
benchmark never imports a command line.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import json
import os
import select
import sys
import tempfile
from collections.abc import Iterator, Sequence
from typing import Any

from onboard.errors import OnboardError

__all__ = [
    "EXIT_INTERRUPTED",
    "EXIT_STDOUT_CLOSED",
    "EXIT_USAGE",
    "emit_json",
    "native_stdout_captured",
    "run_command",
]

EXIT_USAGE = 2  # a bad input, as argparse exits for a bad option
EXIT_INTERRUPTED = 130  # 128 + SIGINT
EXIT_STDOUT_CLOSED = 141  # 128 + SIGPIPE


def emit_json(doc: Any) -> None:
    """Write one machine-readable JSON document to stdout.

    A closed stdout raises :class:`BrokenPipeError`, which :func:`run_command` turns
    into a quiet exit (:data:`EXIT_STDOUT_CLOSED`)."""
    json.dump(doc, sys.stdout, indent=2, sort_keys=False)
    sys.stdout.write("\n")
    sys.stdout.flush()


def _flush_native_stdio() -> None:
    """Flush the C library's stdio buffers (what native code printf'd, not yet written)."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).fflush(None)


@contextlib.contextmanager
def native_stdout_captured() -> Iterator[list[str]]:
    """Keep what native code prints on file descriptor 1 off stdout for the block.

    PyBullet prints its warnings (``b3Warning … createCollisionShape failed``) with C's
    printf, past ``sys.stdout``; on stdout they would corrupt a ``--json`` document.
    The block's native output is captured instead and given, line by line, in the
    yielded list once the block ends. Native code writes to descriptor 1 whatever
    ``sys.stdout`` is; when the process has no descriptor 1 the block runs as it is."""
    lines: list[str] = []
    fd = 1
    try:
        os.fstat(fd)
    except OSError:
        yield lines
        return
    sys.stdout.flush()
    _flush_native_stdio()
    saved = os.dup(fd)
    try:
        with tempfile.TemporaryFile() as sink:
            os.dup2(sink.fileno(), fd)
            try:
                yield lines
            finally:
                _flush_native_stdio()
                os.dup2(saved, fd)
                sink.seek(0)
                text = sink.read().decode("utf-8", "replace")
                lines.extend(line for line in text.splitlines() if line.strip())
    finally:
        os.close(saved)


def _stdout_fd() -> int | None:
    """The file descriptor behind ``sys.stdout``, None when it has none (captured)."""
    try:
        return sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        return None


def _stdout_reader_gone(fd: int | None) -> bool:
    """Whether the broken pipe is stdout's: its reader closed it. Other pipes (a
    subprocess, a socket) can break too; that is a fault, not a reader that stopped."""
    if fd is None:
        return False
    if not hasattr(select, "poll"):  # Windows: stdout is by far the likeliest pipe
        return True
    poller = select.poll()
    poller.register(fd, 0)  # POLLERR and POLLHUP are reported whatever is asked for
    return any(events & (select.POLLERR | select.POLLHUP) for _, events in poller.poll(0))


def _discard_stdout(fd: int) -> None:
    """Point stdout at the null device, so that what is still buffered is dropped at
    exit instead of failing again ("Exception ignored … BrokenPipeError")."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
    finally:
        os.close(devnull)


def run_command(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run the chosen command (``args.func``); its exit status, 2 with
    one line on stderr for an :class:`OnboardError`, 130 on an interrupt, 141 without a
    word when the reader of stdout has gone."""
    try:
        args = parser.parse_args(argv)
        status = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed stdout fails here, not at interpreter exit
        return status
    except OnboardError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{parser.prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        fd = _stdout_fd()
        if fd is None or not _stdout_reader_gone(fd):
            raise
        _discard_stdout(fd)
        return EXIT_STDOUT_CLOSED
