"""``onboard bench daemon``: the daemon's start, footprint, throughput and clearing rate.

Six measures of ``onboard run``, each side by side with its baseline in one run, medians
over --runs repetitions (the closed-loop matrix over --seeds seeds instead):

1. **Start to READY**: from spawning ``onboard run`` (a real process, recording into a
   temporary folder, connected over zenoh loopback to ``sim-hw serve``) to the READY=1
   datagram on a notify socket the benchmark binds, as systemd would (target ≤ 1.5 s).
2. **Resident memory** of that process (VmRSS and its peak VmHWM, /proc/PID/status)
   after READY and after its first plan (target ≤ 150 MB).
3. **Recording overhead**: wire messages (an object map of 3 objects, a pose, a
   hardware state) decoded, validated and recorded to MCAP through the recorded
   transport over the in-memory one, per second, against the same without recording
   (target ≤ 5 % more time per message); and the daemon's own per-tick work (its main
   loop's CPU time outside searches, per second of sim time) in closed-loop runs with
   recording.enabled true and false.
4. **Planning under a flood**: imagined pushes per second of a planning search (TTS,
   --iterations iterations, the probe scenario) in the main thread, while a daemon
   running in this process (recording, on sim time) is flooded with --flood-rate
   messages per second (garbage, wrong types, stamps too far ahead or behind, unknown
   objects: each refused and recorded), against the same search with no flood. Judged
   (target: at most 20 % fewer): the flood comes from another process, as it would
   over the network, a zenoh peer connected over tcp/127.0.0.1 to the daemon's own
   zenoh peer, so that only the receiving side's cost (decoding, validating, rate
   limiting, recording) falls on this process. Reported beside it, not judged: the
   flood from a thread of this process through the in-memory bus, whose own cost of
   publishing is charged to the search too. The flood rate achieved and the messages
   the daemon's transport accepted and refused (by error) are reported as measured.
5. **Map to first plan**: wall time from the arrival of the map that shows the
   blockage to the daemon's first plan decision, in the closed-loop runs (target ≤
   --budget-s + 100 ms); beside it, how long the planning session's call took and how
   much of it was probing the objects (outside the search's budget) and the search.
6. **Closed loop against open loop** on the scenario suite (--scenarios) over --seeds
   seeds (the sim's noise seed and planning.seed): each case runs the daemon and the
   emulated world in one process (python -m sim_hw.closed_loop, a subprocess: onboard
   never imports sim_hw), object-SLAM's range 5 m in both modes so that the first map
   holds every object; execution.closed_loop=false is the open loop. A case is
   cleared when the daemon reached CLEARED and its goal; else failed, out of sim time
   (180 s) or out of --timeout-s wall time. Cleared rates per mode, overall and among
   the cases whose first plan reaches the goal in the imagination (target: closed loop
   ≥ 95 % of those).

The probe scenario (measures 1, 2, 4 and the daemon part of 3) is the chosen scenario
with the most objects. Without sim-hw installed, measure 2 after a plan and measures 3
(daemon part), 5 and 6 are left out (null). The machine's load average is reported at
the start and the end: these are wall-clock figures.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager, suppress
from pathlib import Path
from typing import Any

from onboard.bench import add_parser, check_count, check_seconds
from onboard.errors import ConfigError

__all__ = ["format_figures", "register", "run", "summarise_cases"]

READY_TARGET_S = 1.5
MEMORY_TARGET_MB = 150.0
RECORDING_TARGET = 0.05  # at most 5 % more time per message
FLOOD_TARGET = 0.20  # at most 20 % fewer imagined pushes per second
PLAN_LATENCY_MARGIN_S = 0.1
CLOSED_LOOP_TARGET = 0.95
SENSING_RANGE_M = 5.0
SIM_LIMIT_S = 180.0
ROBOT_ID = "epuck-01"
_SPAWN_TIMEOUT_S = 60.0  # a process that has not said it started by then failed
_STOP_TIMEOUT_S = 15.0
_CASE_GRACE_S = 60.0  # beyond --timeout-s: the helper's own start and stop
_FLOOD_ALONE_S = 1.0  # the flood with no search beside it, to see what it reaches


def _median(xs: list[float]) -> float | None:
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else None


def _round(x: float | None, digits: int = 4) -> float | None:
    return None if x is None else round(x, digits)


def _toml(text: str) -> str:
    return json.dumps(text)  # a JSON string is a TOML basic string


def _split(value: str) -> list[str]:
    return [s.strip() for s in value.split(",") if s.strip()]


# -- options -------------------------------------------------------------------------------


def _known_scenarios() -> list[str]:
    from onboard.paths import scenarios_dir

    return sorted(p.stem for p in scenarios_dir().glob("*.json"))


def _check_options(args: argparse.Namespace) -> list[str]:
    """The scenarios asked for; a ConfigError naming the option for anything that would
    crash or make a meaningless run."""
    check_count(args.runs, "--runs", maximum=100, hint="repetitions of each measure, e.g. 3")
    check_count(args.seeds, "--seeds", maximum=100, hint="seeds per scenario and mode, e.g. 3")
    check_seconds(args.budget_s, "--budget-s", hint="the daemon's planning budget, e.g. 2")
    check_seconds(args.timeout_s, "--timeout-s", hint="wall seconds per closed-loop case, e.g. 120")
    check_count(
        args.messages,
        "--messages",
        minimum=100,
        maximum=10_000_000,
        hint="messages per throughput run, e.g. 30000",
    )
    check_count(
        args.iterations,
        "--iterations",
        maximum=100_000,
        hint="iterations of the search planned under the flood, e.g. 40",
    )
    check_count(
        args.flood_rate,
        "--flood-rate",
        maximum=1_000_000,
        hint="messages per second the flood sends, e.g. 10000",
    )
    known = _known_scenarios()
    if not known:
        raise ConfigError(
            "no scenarios shipped",
            subject="--scenarios",
            hint="`sim-hw scenarios --export models/scenarios` writes the suite",
        )
    names = list(dict.fromkeys(_split(args.scenarios))) if args.scenarios is not None else known
    unknown = [n for n in names if n not in known]
    if not names or unknown:
        raise ConfigError(
            f"unknown scenario {', '.join(map(repr, unknown))}" if unknown else "no scenario given",
            subject="--scenarios",
            hint=f"comma-separated, from {', '.join(known)}",
        )
    if args.out is not None:
        out = Path(args.out)
        if out.is_dir():
            raise ConfigError("is a folder", subject="--out", hint="give a file name")
        if not out.parent.is_dir():
            raise ConfigError(
                "its folder does not exist", subject="--out", hint=f"create {out.parent} first"
            )
    return names


# -- the emulated world, as other processes -----------------------------------------------


def _sim_hw_scenarios() -> list[str] | None:
    """The suite in sim-hw's order (easiest first), None when sim-hw is not installed."""
    try:
        r = subprocess.run(
            [sys.executable, "-m", "sim_hw.closed_loop", "--list", "--json"],
            capture_output=True,
            text=True,
            timeout=_SPAWN_TIMEOUT_S,
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    if r.returncode != 0:
        return None
    try:
        names = json.loads(r.stdout)
    except json.JSONDecodeError:
        return None
    return [str(n) for n in names] if isinstance(names, list) else None


class _Lines:
    """A child's stderr read line by line in a thread; waits on a line with a deadline."""

    def __init__(self, stream: Any) -> None:
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream: Any) -> None:
        for line in stream:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def wait_for(self, test: Callable[[str], bool], timeout_s: float) -> str | None:
        """The first line passing ``test`` (seen already or within ``timeout_s``)."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for line in self.lines:
                    if test(line):
                        return line
                left = deadline - time.monotonic()
                if self._closed or left <= 0:
                    return None
                self._cond.wait(left)

    def tail(self, n: int = 5) -> str:
        with self._cond:
            return "\n".join(self.lines[-n:])


def _stop(proc: subprocess.Popen[str]) -> int | None:
    """SIGTERM, then SIGKILL after a while; the exit status (None if it had to be killed)."""
    if proc.poll() is not None:
        return proc.returncode
    proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(_STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        return None


def _proc_status_mb(pid: int) -> dict[str, float] | None:
    """VmRSS and VmHWM of process ``pid`` in MB (10**6 bytes); None without /proc."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    out: dict[str, float] = {}
    for line in text.splitlines():
        name, _, rest = line.partition(":")
        if name in ("VmRSS", "VmHWM"):
            out[name] = round(int(rest.split()[0]) * 1024 / 1e6, 1)  # the kernel's kB is KiB
    return out or None


@contextmanager
def _sim_hw_serving(scenario: str, seed: int) -> Iterator[int]:
    """``sim-hw serve`` on a free loopback port, in lockstep at real time; the port."""
    from onboard.transport.zenoh import free_loopback_port

    last = ""
    for _ in range(3):
        port = free_loopback_port()
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "sim_hw",
                "serve",
                "--scenario",
                scenario,
                "--robots",
                "1",
                "--listen",
                f"tcp/127.0.0.1:{port}",
                "--speed",
                "1",
                "--lockstep",
                "--sensing-range-m",
                str(SENSING_RANGE_M),
                "--seed",
                str(seed),
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        lines = _Lines(proc.stderr)
        if lines.wait_for(lambda s: s.startswith("sim-hw serve:"), _SPAWN_TIMEOUT_S):
            try:
                yield port
            finally:
                _stop(proc)
            return
        _stop(proc)
        last = lines.tail()
    raise ConfigError(
        f"sim-hw serve did not start ({last or 'no output'})",
        subject="sim-hw",
        hint="run `sim-hw serve --scenario two-boxes --robots 1` to see why",
    )


_IMPORTS = "import onboard.cli, onboard.daemon.run, onboard.transport.zenoh"


def _python_s(code: str) -> float | None:
    """Wall time of ``python -c code`` from spawn to exit; None when it fails."""
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=_SPAWN_TIMEOUT_S)
    return round(time.monotonic() - t0, 4) if r.returncode == 0 else None


def _start_run(
    scenario: str, seed: int, budget_s: float, tmp: Path, *, with_world: bool
) -> dict[str, Any]:
    """Measures 1 and 2 once: spawn ``onboard run``, time READY=1, read its memory after
    READY and (with the world) after its first plan, stop it."""
    notify_path = tmp / "notify"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(notify_path))
    state = tmp / "state"

    def spawn(connect: list[str], listen: list[str]) -> tuple[subprocess.Popen[str], float]:
        argv = [sys.executable, "-m", "onboard", "run"]
        for s in (
            f"robot.id={_toml(ROBOT_ID)}",
            f"world.scenario={_toml(scenario)}",
            f"world.sensing_range_m={SENSING_RANGE_M}",
            f"state.dir={_toml(str(state))}",
            f"recording.dir={_toml(str(state / 'recordings'))}",
            f"planning.budget_s={budget_s!r}",
            f"planning.seed={seed}",
            f"zenoh.connect={json.dumps(connect)}",
            f"zenoh.listen={json.dumps(listen)}",
        ):
            argv += ["--set", s]
        env = {**os.environ, "NOTIFY_SOCKET": str(notify_path), "PYTHONUNBUFFERED": "1"}
        env.pop("WATCHDOG_USEC", None)
        env.pop("WATCHDOG_PID", None)
        t0 = time.monotonic()
        proc = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        return proc, t0

    def measure(proc: subprocess.Popen[str], t0: float) -> dict[str, Any]:
        lines = _Lines(proc.stderr)
        out: dict[str, Any] = {
            "ready_s": None,
            "start_s": None,
            "memory_ready_mb": None,
            "memory_plan_mb": None,
            "planned": False,
            "exit_status": None,
        }
        deadline = t0 + _SPAWN_TIMEOUT_S
        sock.settimeout(1.0)
        while out["ready_s"] is None and time.monotonic() < deadline and proc.poll() is None:
            try:
                datagram = sock.recv(4096)
            except TimeoutError:
                continue
            if b"READY=1" in datagram.split(b"\n"):
                out["ready_s"] = round(time.monotonic() - t0, 4)
        if out["ready_s"] is None:
            out["error"] = f"no READY=1 ({lines.tail() or 'no output'})"
            out["exit_status"] = _stop(proc)
            return out
        out["memory_ready_mb"] = _proc_status_mb(proc.pid)
        said = lines.wait_for(lambda s: ": ready in " in s, 5.0)
        if said is not None:
            with suppress(IndexError, ValueError):
                out["start_s"] = float(said.rsplit("ready in ", 1)[1].split()[0])
        if with_world:
            plan = lines.wait_for(lambda s: ": plan 1:" in s, _SPAWN_TIMEOUT_S + 2 * budget_s)
            if plan is not None:
                out["planned"] = True
                out["memory_plan_mb"] = _proc_status_mb(proc.pid)
            else:
                out["error"] = f"no plan ({lines.tail()})"
        out["exit_status"] = _stop(proc)
        return out

    try:
        if with_world:
            with _sim_hw_serving(scenario, seed) as port:
                proc, t0 = spawn([f"tcp/127.0.0.1:{port}"], [])
                return measure(proc, t0)
        from onboard.transport.zenoh import free_loopback_port

        proc, t0 = spawn([], [f"tcp/127.0.0.1:{free_loopback_port()}"])
        return measure(proc, t0)
    finally:
        sock.close()


def _closed_loop_case(
    scenario: str,
    seed: int,
    *,
    closed_loop: bool,
    recording: bool,
    budget_s: float,
    timeout_s: float,
) -> dict[str, Any]:
    """One case of ``python -m sim_hw.closed_loop`` in a subprocess."""
    argv = [
        sys.executable,
        "-m",
        "sim_hw.closed_loop",
        "--scenario",
        scenario,
        "--seed",
        str(seed),
        "--budget-s",
        repr(budget_s),
        "--timeout-s",
        repr(timeout_s),
        "--sim-limit-s",
        repr(SIM_LIMIT_S),
        "--sensing-range-m",
        repr(SENSING_RANGE_M),
        "--json",
    ]
    if not closed_loop:
        argv.append("--open-loop")
    if not recording:
        argv.append("--no-recording")
    base = {
        "scenario": scenario,
        "seed": seed,
        "mode": "closed" if closed_loop else "open",
        "recording": recording,
        "cleared": False,
    }
    t0 = time.monotonic()
    try:
        r = subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s + _CASE_GRACE_S)
    except subprocess.TimeoutExpired:
        return {
            **base,
            "outcome": "timeout",
            "wall_s": round(time.monotonic() - t0, 3),
            "error": "killed: the case did not end",
        }
    if r.returncode != 0:
        tail = "\n".join(r.stderr.strip().splitlines()[-3:])
        return {**base, "outcome": "error", "error": tail or f"exit status {r.returncode}"}
    try:
        return json.loads(r.stdout)
    except json.JSONDecodeError:
        return {**base, "outcome": "error", "error": "not a JSON result"}


# -- measure 3: validated and recorded messages per second ---------------------------------


def _wire_messages(scenario: str) -> list[tuple[str, bytes]]:
    """One period's worth of realistic wire messages, sealed by ``sim-hw``: an object map
    of 3 objects of ``scenario`` (its first three), a pose, a hardware state."""
    from onboard.clock import SimClock
    from onboard.messages import keys
    from onboard.messages.envelope import Stamper
    from onboard.messages.types import HardwareState, MappedObject, ObjectMap, PoseEstimate
    from onboard.obstruction.plan import load_scene

    scene = load_scene(scenario)
    objs = list(scene.objects)
    while len(objs) < 3:
        objs += list(scene.objects)
    diag = (9e-6, 9e-6, 9e-6, 0.0, 0.0, 3e-4)
    cov = tuple(diag[r] if r == c else 0.0 for r in range(6) for c in range(6))
    mapped = tuple(
        MappedObject(
            o.spec.object_id if i < len(scene.objects) else f"{o.spec.object_id}-{i}",
            o.spec.object_id,
            tuple(float(v) for v in o.position_m),
            tuple(float(v) for v in o.orientation_xyzw),
            cov,
        )
        for i, o in enumerate(objs[:3])
    )
    clock = SimClock()
    clock.advance(10.0)
    stamper = Stamper("sim-hw", clock.now_ns)
    return [
        (keys.object_map(ROBOT_ID), stamper.seal(keys.object_map(ROBOT_ID), ObjectMap(mapped))),
        (
            keys.pose(ROBOT_ID),
            stamper.seal(
                keys.pose(ROBOT_ID),
                PoseEstimate(-0.5, 0.01, 0.02, (4e-6, 0.0, 0.0, 0.0, 4e-6, 0.0, 0.0, 0.0, 7.6e-5)),
            ),
        ),
        (
            keys.hw_state(ROBOT_ID),
            stamper.seal(
                keys.hw_state(ROBOT_ID),
                HardwareState(1234, 1250, (60, 58, 70, 3000, 2900, 66, 61, 59), 3.9),
            ),
        ),
    ]


def _throughput_once(
    messages: list[tuple[str, bytes]], n: int, tmp: Path, *, recorded: bool
) -> dict[str, Any]:
    """``n`` messages through a MemoryBus to a subscriber that decodes and validates
    them (the transport) and, when ``recorded``, records each accepted one to MCAP."""
    from onboard.clock import SimClock
    from onboard.daemon.config import RecordingConfig
    from onboard.recording.writer import McapRecorder
    from onboard.transport.memory import MemoryBus, MemoryTransport
    from onboard.transport.recorded import RecordedTransport

    bus = MemoryBus()
    sender = MemoryTransport(bus, "sim-hw", clock=SimClock()).open()
    inner = MemoryTransport(bus, ROBOT_ID, clock=SimClock())
    path = tmp / "throughput.mcap"
    recorder = McapRecorder(path, chunk_size=RecordingConfig().chunk_bytes) if recorded else None
    receiver: Any = inner if recorder is None else RecordedTransport(inner, recorder)
    received = [0]

    def count(msg: Any) -> None:
        received[0] += 1

    if recorder is not None:
        recorder.start()
    receiver.open()
    for key in dict.fromkeys(k for k, _ in messages):
        receiver.subscribe(key, count)
    batch = [messages[i % len(messages)] for i in range(n)]
    t0 = time.perf_counter()
    for key, data in batch:
        sender.publish(key, data)
    if recorder is not None:
        recorder.finish()  # the last chunk's compression and the summary are part of it
    elapsed = time.perf_counter() - t0
    receiver.close()
    sender.close()
    size = path.stat().st_size if recorder is not None else 0
    if path.exists():
        path.unlink()
    return {
        "recorded": recorded,
        "messages": n,
        "accepted": received[0],
        "rejected": inner.stats().rejected,
        "elapsed_s": round(elapsed, 4),
        "msgs_per_s": round(n / elapsed, 1),
        "bytes_per_message": round(size / n, 1) if recorded else None,
    }


# -- measure 4: planning under a flood ------------------------------------------------------


def _flood_messages(scenario: str, now_ns: int, seed: int) -> list[tuple[str, bytes, str]]:
    """The flood, as (key, bytes, kind): garbage, a wrong type on a key, a truncated
    envelope (the transport refuses these), stamps too far ahead or behind the daemon's
    clock and a map of unknown objects (valid on the wire; the daemon refuses them)."""
    import numpy as np

    from onboard.messages import keys
    from onboard.messages.envelope import Envelope, encode
    from onboard.messages.types import HardwareState, MappedObject, ObjectMap, PoseEstimate

    rng = np.random.default_rng(seed)
    hw, pose, omap = keys.hw_state(ROBOT_ID), keys.pose(ROBOT_ID), keys.object_map(ROBOT_ID)
    cov6 = tuple(1e-6 if r == c else 0.0 for r in range(6) for c in range(6))
    cov3 = (4e-6, 0.0, 0.0, 0.0, 4e-6, 0.0, 0.0, 0.0, 7.6e-5)
    state = HardwareState(1, 2, (60,) * 8, 3.9)
    a_pose = PoseEstimate(0.1, 0.0, 0.0, cov3)
    unknown = ObjectMap(
        tuple(
            MappedObject(
                f"thing-{i}", f"no-such-model-{i}", (0.1 * i, 0.0, 0.02), (0.0, 0.0, 0.0, 1.0), cov6
            )
            for i in range(3)
        )
    )
    ahead, behind = now_ns + 30 * 10**9, max(0, now_ns - 60 * 10**9)
    good_map = encode(Envelope("sim-hw", 1, now_ns, unknown))
    out: list[tuple[str, bytes, str]] = []
    for i in range(64):
        out.append((hw, rng.bytes(int(rng.integers(1, 200))), "garbage"))
        out.append((hw, encode(Envelope("sim-hw", i, now_ns, a_pose)), "wrong type"))
        out.append((omap, good_map[: int(rng.integers(1, len(good_map)))], "truncated"))
        out.append((pose, encode(Envelope("sim-hw", i, ahead, a_pose)), "ahead"))
        out.append((hw, encode(Envelope("sim-hw", i, behind, state)), "behind"))
        out.append((omap, encode(Envelope("sim-hw", i, now_ns, unknown)), "unknown objects"))
    return out


def _messages_digest(messages: list[tuple[str, bytes, str]]) -> str:
    """A digest of the flood's keys and bytes: the child's flood is the parent's."""
    import hashlib

    h = hashlib.sha256()
    for key, data, _ in messages:
        h.update(key.encode())
        h.update(len(data).to_bytes(4, "big"))
        h.update(data)
    return h.hexdigest()


def _drained(daemon: Any, timeout_s: float = 10.0) -> None:
    """Wait until the daemon's loop has taken (or dropped) every message it accepted."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if daemon.processed + daemon.dropped >= daemon.transport.stats().received:
            return
        time.sleep(0.005)


class _Flood:
    """A thread sending the flood at ``rate`` per second, catching up when late."""

    def __init__(self, transport: Any, messages: list[tuple[str, bytes, str]], rate: int) -> None:
        self.transport = transport
        self.messages = messages
        self.rate = rate
        self.sent = 0
        self.elapsed_s = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="flood", daemon=True)

    def _run(self) -> None:
        t0 = time.perf_counter()
        n = len(self.messages)
        step_s = 0.002
        while not self._stop.is_set():
            due = int((time.perf_counter() - t0) * self.rate)
            while self.sent < due and not self._stop.is_set():
                key, data, _ = self.messages[self.sent % n]
                self.transport.publish(key, data)
                self.sent += 1
            self._stop.wait(step_s)
        self.elapsed_s = time.perf_counter() - t0

    def __enter__(self) -> _Flood:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    @property
    def achieved_per_s(self) -> float:
        return self.sent / self.elapsed_s if self.elapsed_s > 0 else 0.0


# The flood's own process: ``python -c`` of this, with the port, the scenario, the
# daemon's sim time and the rate as arguments (see :func:`_flood_sender`).
_FLOOD_CHILD = (
    "import sys\n"
    "from onboard.bench.daemon import _flood_sender\n"
    "raise SystemExit(_flood_sender(sys.argv[1:]))\n"
)
_FLOOD_LINK_S = 20.0  # the child's zenoh peer to see the daemon's liveliness token
_FLOOD_REPLY_S = 15.0  # the child's answer to one command
_FLOOD_MAX_S = 600.0  # a flood nobody stops ends by itself


def _flood_sender(argv: list[str]) -> int:
    """The flood's process: a zenoh peer connecting to ``tcp/127.0.0.1:PORT`` that waits
    for the daemon's liveliness token, then obeys one command a line on stdin (``SEQ
    tick``: publish the sim clock at NOW_NS; ``SEQ flood``: start the flood at RATE per
    second; ``SEQ stop``: stop it), answering each with a JSON line holding ``seq`` on
    stdout (``stop``: how many it sent in how long). Ends at the end of stdin."""
    from onboard.clock import SimClock
    from onboard.messages import keys
    from onboard.messages.types import SimClockTick
    from onboard.transport.zenoh import ZenohConfig, ZenohTransport

    port, scenario, now_ns, rate = int(argv[0]), argv[1], int(argv[2]), int(argv[3])
    messages = _flood_messages(scenario, now_ns, seed=0)

    def say(doc: dict[str, Any]) -> None:
        sys.stdout.write(json.dumps(doc) + "\n")
        sys.stdout.flush()

    transport = ZenohTransport(ZenohConfig.loopback(None, (port,)), "flood", clock=SimClock())
    with transport:
        deadline = time.monotonic() + _FLOOD_LINK_S
        while not transport.alive(keys.alive(ROBOT_ID), timeout_s=0.5):
            if time.monotonic() > deadline:
                say({"seq": 0, "error": f"no daemon token within {_FLOOD_LINK_S:g} s"})
                return 1
        say({"seq": 0, "linked": True, "messages_sha256": _messages_digest(messages)})
        flood: _Flood | None = None
        timer: threading.Timer | None = None
        try:
            for line in sys.stdin:
                seq, _, command = line.strip().partition(" ")
                if command == "tick":
                    transport.publish(keys.SIM_CLOCK, SimClockTick(now_ns))
                    say({"seq": int(seq), "ticked": now_ns})
                elif command == "flood" and flood is None:
                    flood = _Flood(transport, messages, rate).__enter__()
                    timer = threading.Timer(_FLOOD_MAX_S, flood._stop.set)
                    timer.daemon = True
                    timer.start()
                    say({"seq": int(seq), "flooding": rate})
                elif command == "stop" and flood is not None:
                    flood.__exit__()
                    if timer is not None:
                        timer.cancel()
                    say(
                        {
                            "seq": int(seq),
                            "sent": flood.sent,
                            "elapsed_s": round(flood.elapsed_s, 4),
                            "per_s": round(flood.achieved_per_s, 1),
                        }
                    )
                    flood = None
                else:
                    say({"seq": int(seq or 0), "error": f"unknown command {line.strip()!r}"})
        finally:
            if flood is not None:
                flood.__exit__()
    return 0


class _FloodProcess:
    """The flood's process (:func:`_flood_sender`) seen from the benchmark: commands sent
    on its stdin, answers awaited with a deadline; killed when the block ends."""

    def __init__(self, port: int, scenario: str, now_ns: int, rate: int) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _FLOOD_CHILD, str(port), scenario, str(now_ns), str(rate)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.out = _Lines(self.proc.stdout)
        self.err = _Lines(self.proc.stderr)
        self._seq = 0

    def answer(self, seq: int, timeout_s: float) -> dict[str, Any]:
        """The child's answer to command ``seq``; a ConfigError (with its stderr) if none."""

        def is_answer(line: str) -> bool:
            try:
                doc = json.loads(line)
            except json.JSONDecodeError:
                return False
            return isinstance(doc, dict) and doc.get("seq") == seq

        line = self.out.wait_for(is_answer, timeout_s)
        doc = None if line is None else json.loads(line)
        if doc is None or "error" in doc:
            raise ConfigError(
                f"the flood's process failed ({doc['error'] if doc else 'no answer'}; "
                f"exit {self.proc.poll()}): {self.err.tail()}",
                subject="--flood-rate",
                hint="is zenoh installed? `onboard bench daemon` floods over tcp/127.0.0.1",
            )
        return doc

    def command(self, name: str, timeout_s: float = _FLOOD_REPLY_S) -> dict[str, Any]:
        self._seq += 1
        assert self.proc.stdin is not None
        try:
            self.proc.stdin.write(f"{self._seq} {name}\n")
            self.proc.stdin.flush()
        except OSError:
            pass  # the child is gone: answer() says so with its stderr
        return self.answer(self._seq, timeout_s)

    def __enter__(self) -> _FloodProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        with suppress(OSError):
            if self.proc.stdin is not None:
                self.proc.stdin.close()  # the end of its commands: it stops and exits
        try:
            self.proc.wait(_STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def _flood_daemon(
    scenario: str, state: Path, transport: Any
) -> tuple[Any, threading.Thread, list[BaseException]]:
    """A Daemon on ``transport`` recording into ``state``, running in a thread, READY;
    the thread, and what it raised (filled in when it does)."""
    from onboard.daemon.config import load_config
    from onboard.daemon.run import Daemon
    from onboard.daemon.systemd import Notifier

    config = load_config(
        None,
        [
            f"robot.id={_toml(ROBOT_ID)}",
            f"world.scenario={_toml(scenario)}",
            f"state.dir={_toml(str(state))}",
            f"recording.dir={_toml(str(state / 'recordings'))}",
            'clock.source="sim"',
        ],
    )
    daemon = Daemon(config, transport=transport, notifier=Notifier(None), verbose=False)
    failure: list[BaseException] = []

    def run_daemon() -> None:
        try:
            daemon.run()
        except BaseException as exc:  # reported below, never lost in a thread
            failure.append(exc)

    thread = threading.Thread(target=run_daemon, name="daemon", daemon=True)
    thread.start()
    deadline = time.monotonic() + _SPAWN_TIMEOUT_S
    while daemon.ready_s is None and not failure and time.monotonic() < deadline:
        time.sleep(0.01)  # the daemon's start: at most a second or two
    if daemon.ready_s is None:
        daemon.request_stop()
        thread.join(_STOP_TIMEOUT_S)
        raise ConfigError(
            f"the daemon did not start ({failure[0] if failure else 'no READY'})",
            subject=scenario,
            hint="try `onboard run --check --set world.scenario=...`",
        )
    return daemon, thread, failure


def _counters(daemon: Any) -> dict[str, Any]:
    st = daemon.transport.stats()
    return {
        "accepted": st.received,
        "refused_by_transport": st.rejected,
        "refused_by_daemon": daemon.refused,
        "dropped": daemon.dropped,
        "processed": daemon.processed,
        "refused_by_error": dict(st.rejected_by_error),
    }


def _counted(before: dict[str, Any], after: dict[str, Any]) -> dict[str, Any]:
    """What happened between two :func:`_counters`."""
    out = {k: after[k] - before[k] for k in after if k != "refused_by_error"}
    b, a = before["refused_by_error"], after["refused_by_error"]
    out["refused_by_error"] = {k: a[k] - b.get(k, 0) for k in sorted(a) if a[k] != b.get(k, 0)}
    return out


def _arrived(daemon: Any, before: dict[str, Any], sent: int, timeout_s: float = 10.0) -> None:
    """Wait until the daemon's transport accepted or refused ``sent`` messages since
    ``before`` (what is still on the wire), bounded: zenoh may drop some on the way."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        st = daemon.transport.stats()
        seen = st.received + st.rejected - before["accepted"] - before["refused_by_transport"]
        if seen >= sent:
            return
        time.sleep(0.005)


def _flood_variant(
    scenario: str,
    iterations: int,
    rate: int,
    runs: int,
    tmp: Path,
    tick: Callable[[], None],
    *,
    cross_process: bool,
) -> dict[str, Any]:
    """One variant of measure 4: the same search with and without a flood of the daemon,
    alternating. In process: the flood is a thread of this process publishing through
    the in-memory bus (its own cost is charged to the search). Cross process: a child
    process publishes over zenoh to the daemon's zenoh peer on tcp/127.0.0.1."""
    from onboard.clock import SimClock
    from onboard.messages import keys
    from onboard.messages.types import SimClockTick
    from onboard.obstruction.plan import load_scene
    from onboard.obstruction.session import PlanningSession, PlanRequest
    from onboard.paths import models_dir
    from onboard.recall.model import load_model
    from onboard.transport.zenoh import free_loopback_port

    now_ns = 100 * 10**9  # the daemon's clock: 100 s
    messages = _flood_messages(scenario, now_ns, seed=0)
    name = "cross-process" if cross_process else "in-process"
    with ExitStack() as stack:
        if cross_process:
            from onboard.transport.zenoh import ZenohConfig, ZenohTransport

            port = free_loopback_port()
            inner = ZenohTransport(ZenohConfig.loopback(port), ROBOT_ID, clock=SimClock())
        else:
            from onboard.transport.memory import MemoryBus, MemoryTransport

            bus = MemoryBus()
            sender = MemoryTransport(bus, "sim-hw", clock=SimClock()).open()
            stack.callback(sender.close)
            inner = MemoryTransport(bus, ROBOT_ID, clock=SimClock())
        daemon, thread, failure = _flood_daemon(scenario, tmp / f"flood-state-{name}", inner)

        def stop_daemon() -> None:
            daemon.request_stop()
            thread.join(_STOP_TIMEOUT_S)

        stack.callback(stop_daemon)
        if cross_process:
            child = stack.enter_context(_FloodProcess(port, scenario, now_ns, rate))
            linked = child.answer(0, _FLOOD_LINK_S + _FLOOD_REPLY_S)
            if linked.get("messages_sha256") != _messages_digest(messages):
                raise ConfigError(
                    "the flood's process built another flood than this one",
                    subject="--flood-rate",
                    hint="the same onboard must be installed for sys.executable",
                )
            # the link is up when the daemon has taken the clock tick the child sent
            deadline = time.monotonic() + _FLOOD_LINK_S
            while daemon.processed < 1:
                if time.monotonic() > deadline:
                    raise ConfigError(
                        f"the daemon got nothing from the flood's process in {_FLOOD_LINK_S:g} s",
                        subject="--flood-rate",
                        hint="is tcp/127.0.0.1 reachable?",
                    )
                child.command("tick")
                wait_until = time.monotonic() + 0.5
                while daemon.processed < 1 and time.monotonic() < wait_until:
                    time.sleep(0.005)

            @contextmanager
            def flooding() -> Iterator[dict[str, Any]]:
                out: dict[str, Any] = {}
                child.command("flood")
                try:
                    yield out
                finally:
                    done = child.command("stop")
                    out.update(sent=done["sent"], elapsed_s=done["elapsed_s"], per_s=done["per_s"])
        else:
            sender.publish(keys.SIM_CLOCK, SimClockTick(now_ns))

            @contextmanager
            def flooding() -> Iterator[dict[str, Any]]:
                out: dict[str, Any] = {}
                with _Flood(sender, messages, rate) as flood:
                    yield out
                out.update(
                    sent=flood.sent,
                    elapsed_s=round(flood.elapsed_s, 4),
                    per_s=round(flood.achieved_per_s, 1),
                )

        session = PlanningSession(load_model(models_dir()))
        scene = load_scene(scenario)
        request = PlanRequest(scene=scene, algo="tts", budget_s=None, iterations=iterations, seed=0)
        session.plan(PlanRequest(scene=scene, algo="tts", budget_s=None, iterations=1, seed=0))
        quiet: list[dict[str, Any]] = []
        flooded: list[dict[str, Any]] = []

        def flood_doc(sent: dict[str, Any], before: dict[str, Any]) -> dict[str, Any]:
            _arrived(daemon, before, sent["sent"])
            _drained(daemon)
            counted = _counted(before, _counters(daemon))
            return {
                "flood_sent": sent["sent"],
                "flood_s": sent["elapsed_s"],
                "flood_per_s": sent["per_s"],
                **counted,
                "not_arrived": sent["sent"] - counted["accepted"] - counted["refused_by_transport"],
            }

        before = _counters(daemon)
        with flooding() as sent:
            threading.Event().wait(_FLOOD_ALONE_S)  # what the flood reaches with no search
        alone = flood_doc(sent, before)

        def search_doc(r: Any) -> dict[str, Any]:
            return {
                "imagined_pushes": r.imagined_pushes,
                "wall_s": round(r.wall_s, 4),
                "pushes_per_s": round(r.imagined_pushes / r.wall_s, 3),
            }

        for _ in range(runs):
            quiet.append(search_doc(session.plan(request)))
            tick()
            before = _counters(daemon)
            with flooding() as sent:
                r = session.plan(request)
            flooded.append({**search_doc(r), **flood_doc(sent, before)})
            tick()
    q = _median([x["pushes_per_s"] for x in quiet])
    f = _median([x["pushes_per_s"] for x in flooded])
    ratio = f / q if q and f is not None else None
    kinds: dict[str, int] = {}
    for _, _, kind in messages:
        kinds[kind] = kinds.get(kind, 0) + 1
    by_error: dict[str, int] = {}
    for x in flooded:
        for k, v in x["refused_by_error"].items():
            by_error[k] = by_error.get(k, 0) + v
    return {
        "variant": name,
        "flood_from": (
            "a child process, over zenoh (tcp/127.0.0.1) to the daemon's zenoh peer"
            if cross_process
            else "a thread of this process, through the in-memory bus"
        ),
        "scenario": scenario,
        "algo": "tts",
        "iterations": iterations,
        "flood_rate_asked_per_s": rate,
        "flood_mix": {k: round(v / len(messages), 4) for k, v in kinds.items()},
        "flood_alone": alone,
        "quiet": quiet,
        "flooded": flooded,
        "median_pushes_per_s_quiet": _round(q, 3),
        "median_pushes_per_s_flooded": _round(f, 3),
        "ratio": _round(ratio, 4),
        "fewer": _round(None if ratio is None else 1.0 - ratio, 4),
        "median_flood_per_s": _round(_median([x["flood_per_s"] for x in flooded]), 1),
        "median_accepted": _median([x["accepted"] for x in flooded]),
        "median_refused_by_transport": _median([x["refused_by_transport"] for x in flooded]),
        "refused_by_error": dict(sorted(by_error.items())),
        "daemon_failed": [repr(e) for e in failure],
    }


def _flood_section(
    scenario: str, iterations: int, rate: int, runs: int, tmp: Path, tick: Callable[[], None]
) -> dict[str, Any]:
    """Measure 4, both variants; the cross-process one is the one judged."""
    in_process = _flood_variant(scenario, iterations, rate, runs, tmp, tick, cross_process=False)
    cross = _flood_variant(scenario, iterations, rate, runs, tmp, tick, cross_process=True)
    return {"judged": "cross_process", "cross_process": cross, "in_process": in_process}


# -- the closed-loop matrix -----------------------------------------------------------------


def summarise_cases(cases: list[dict[str, Any]]) -> dict[str, Any]:
    """Per mode (``closed``, ``open``): cleared cases overall and among those whose first
    plan reaches the goal in the imagination, with medians of pushes, replans, sim and
    wall time over the cleared ones."""
    out: dict[str, Any] = {}
    for mode in ("closed", "open"):
        cs = [c for c in cases if c.get("mode") == mode]
        if not cs:
            continue
        planned = [c for c in cs if (c.get("first_plan") or {}).get("reaches_goal")]
        cleared = [c for c in cs if c.get("cleared")]
        outcomes: dict[str, int] = {}
        for c in cs:
            outcomes[c.get("outcome", "error")] = outcomes.get(c.get("outcome", "error"), 0) + 1
        out[mode] = {
            "cases": len(cs),
            "cleared": len(cleared),
            "cleared_rate": round(len(cleared) / len(cs), 4),
            "planned": len(planned),
            "cleared_of_planned": sum(bool(c.get("cleared")) for c in planned),
            "cleared_rate_of_planned": (
                round(sum(bool(c.get("cleared")) for c in planned) / len(planned), 4)
                if planned
                else None
            ),
            "way_cleared": sum(bool((c.get("decisions") or {}).get("cleared")) for c in cs),
            "outcomes": dict(sorted(outcomes.items())),
            "median_pushes": _median([c["pushes"] for c in cleared if c.get("pushes") is not None]),
            "median_replans": _median([c["replans"] for c in cs if c.get("replans") is not None]),
            "median_sim_s": _median([c["sim_s"] for c in cleared if c.get("sim_s") is not None]),
            "median_wall_s": _median([c["wall_s"] for c in cleared if c.get("wall_s") is not None]),
        }
    return out


def _case_line(c: dict[str, Any]) -> str:
    fp = c.get("first_plan") or {}
    reaches = "-" if not fp else ("yes" if fp.get("reaches_goal") else "no")

    def num(k: str, spec: str = "") -> str:
        v = c.get(k)
        return "-" if v is None else format(v, spec)

    return (
        f"{c['scenario']:<14} {c['seed']:>4} {c['mode']:>6} {c.get('outcome', '-'):>9} "
        f"{reaches:>6} {num('plans'):>5} {num('pushes'):>6} {num('replans'):>7} "
        f"{num('sim_s', '.1f'):>7} {num('wall_s', '.1f'):>7} {num('map_to_plan_s', '.2f'):>8}"
    )


_CASE_HEADER = (
    f"{'scenario':<14} {'seed':>4} {'mode':>6} {'outcome':>9} {'plan→':>6} {'plans':>5} "
    f"{'pushes':>6} {'replans':>7} {'sim s':>7} {'wall s':>7} {'map→plan':>8}"
)


# -- the document ----------------------------------------------------------------------------


def _target(
    text: str, value: float | None, limit: float, unit: str, *, at_least: bool = False, **extra: Any
) -> dict[str, Any]:
    """A target: met when ``value`` is at most ``limit`` (``at_least``: at least); None
    when the measure has no value."""
    met = None if value is None else (value >= limit if at_least else value <= limit)
    return {"target": text, "value": value, "met": met, "unit": unit, **extra}


def _targets(doc: dict[str, Any], budget_s: float) -> list[dict[str, Any]]:
    m = doc["memory"]
    peak = m["median_vmhwm_plan_mb"]
    if peak is None:
        peak = m["median_vmhwm_ready_mb"]
    rec = doc["recording"]
    fl, inproc = doc["flood"]["cross_process"], doc["flood"]["in_process"]
    out = [
        _target(f"start to READY ≤ {READY_TARGET_S:g} s", doc["startup"]["median_ready_s"],
                READY_TARGET_S, "s"),
        _target(f"resident memory ≤ {MEMORY_TARGET_MB:g} MB (peak, after a plan)", peak,
                MEMORY_TARGET_MB, "MB"),
        _target(f"recording overhead ≤ {RECORDING_TARGET:.0%} (per message)", rec["overhead"],
                RECORDING_TARGET, "ratio"),
    ]  # fmt: skip
    if rec["daemon"] is not None:
        out.append(
            _target(
                f"recording overhead ≤ {RECORDING_TARGET:.0%} (the daemon's per-tick work)",
                rec["daemon"]["overhead"], RECORDING_TARGET, "ratio",
            )
        )  # fmt: skip
    out.append(
        _target(
            f"at most {FLOOD_TARGET:.0%} fewer imagined pushes/s under a flood from another "
            f"process of {fl['flood_rate_asked_per_s']}/s (achieved {fl['median_flood_per_s']}/s)",
            fl["fewer"], FLOOD_TARGET, "fraction",
            in_process_value=inproc["fewer"],  # the flood a thread of the victim: not judged
        )
    )  # fmt: skip
    fp = doc["first_plan"]
    if fp is not None:
        limit = budget_s + PLAN_LATENCY_MARGIN_S
        out.append(
            _target(
                f"map showing the blockage to first plan ≤ budget + "
                f"{PLAN_LATENCY_MARGIN_S * 1000:.0f} ms ({limit:g} s)",
                fp["median_map_to_plan_s"], limit, "s",
            )
        )  # fmt: skip
    cl = doc["closed_loop"]
    if cl is not None and "closed" in cl["summary"]:
        out.append(
            _target(
                f"closed loop clears ≥ {CLOSED_LOOP_TARGET:.0%} of the cases whose first plan "
                "reaches the goal",
                cl["summary"]["closed"]["cleared_rate_of_planned"], CLOSED_LOOP_TARGET, "rate",
                at_least=True,
            )
        )  # fmt: skip
    return out


def _fmt(x: Any, spec: str = "") -> str:
    return "-" if x is None else format(x, spec)


def _figure_rows(doc: dict[str, Any]) -> list[tuple[str, str, str]]:
    """(measure, value, detail) per line of :func:`format_figures`."""
    s, m, rec = doc["startup"], doc["memory"], doc["recording"]
    rows = [
        ("start to READY (spawn → READY=1)", f"{_fmt(s['median_ready_s'], '.3f')} s",
         f"python alone {_fmt(s['median_python_s'], '.3f')} s, with the daemon's imports "
         f"{_fmt(s['median_imports_s'], '.3f')} s; Daemon.start "
         f"{_fmt(s['median_start_s'], '.3f')} s"),
        ("memory after READY, VmRSS / VmHWM",
         f"{_fmt(m['median_vmrss_ready_mb'])} / {_fmt(m['median_vmhwm_ready_mb'])} MB", ""),
        ("memory after a plan, VmRSS / VmHWM",
         f"{_fmt(m['median_vmrss_plan_mb'])} / {_fmt(m['median_vmhwm_plan_mb'])} MB", ""),
        ("validated msgs/s, recorded / not",
         f"{_fmt(rec['median_recorded_msgs_per_s'], '.0f')} / "
         f"{_fmt(rec['median_plain_msgs_per_s'], '.0f')}",
         f"{_fmt(rec['overhead'], '+.1%')} time per message; "
         f"{_fmt(rec['median_bytes_per_message'], '.0f')} B recorded per message"),
    ]  # fmt: skip
    d = rec["daemon"]
    if d is not None:
        rows.append((
            "daemon per-tick CPU ms/sim s, rec / not",
            f"{_fmt(d['median_work_cpu_ms_per_sim_s_recorded'], '.1f')} / "
            f"{_fmt(d['median_work_cpu_ms_per_sim_s_plain'], '.1f')}",
            f"{_fmt(d['overhead'], '+.1%')}; wall per sim s "
            f"{_fmt(d['median_wall_per_sim_s_recorded'], '.3f')} / "
            f"{_fmt(d['median_wall_per_sim_s_plain'], '.3f')} ({d['scenario']})",
        ))  # fmt: skip
    for variant, label in (
        ("cross_process", "flood from a process"),
        ("in_process", "flood from a thread"),
    ):
        fl = doc["flood"][variant]
        alone = fl.get("flood_alone") or {}
        errors = ", ".join(f"{k} {v}" for k, v in fl["refused_by_error"].items()) or "none"
        rows.append((
            f"imagined pushes/s, flooded / quiet ({label})",
            f"{_fmt(fl['median_pushes_per_s_flooded'], '.1f')} / "
            f"{_fmt(fl['median_pushes_per_s_quiet'], '.1f')}",
            f"ratio {_fmt(fl['ratio'], '.3f')}; flood {_fmt(fl['median_flood_per_s'], '.0f')}/s "
            f"achieved of {fl['flood_rate_asked_per_s']}/s (alone "
            f"{_fmt(alone.get('flood_per_s'), '.0f')}/s); accepted "
            f"{_fmt(fl['median_accepted'], 'g')}, refused "
            f"{_fmt(fl['median_refused_by_transport'], 'g')} by the transport (median a run; "
            f"all runs: {errors})",
        ))  # fmt: skip
    fp = doc["first_plan"]
    if fp is not None:
        rows.append((
            "map showing the blockage → first plan",
            f"{_fmt(fp['median_map_to_plan_s'], '.3f')} s",
            f"max {_fmt(fp['max_map_to_plan_s'], '.3f')} s; the session's plan call "
            f"{_fmt(fp['median_session_plan_s'], '.3f')} s: probing "
            f"{_fmt(fp['median_probe_s'], '.3f')} s, search "
            f"{_fmt(fp['median_search_wall_s'], '.3f')} s ({fp['cases']} cases)",
        ))  # fmt: skip
    cl = doc["closed_loop"]
    for mode in ("closed", "open"):
        sm = None if cl is None else cl["summary"].get(mode)
        if sm is None:
            continue
        rows.append((
            f"{mode} loop: cleared (of planned)",
            f"{sm['cleared']}/{sm['cases']} ({sm['cleared_of_planned']}/{sm['planned']})",
            f"{_fmt(sm['cleared_rate'], '.0%')} ({_fmt(sm['cleared_rate_of_planned'], '.0%')}); "
            f"way cleared {sm['way_cleared']}; median replans {_fmt(sm['median_replans'], 'g')}, "
            f"pushes {_fmt(sm['median_pushes'], 'g')}, sim {_fmt(sm['median_sim_s'], '.1f')} s, "
            f"wall {_fmt(sm['median_wall_s'], '.1f')} s",
        ))  # fmt: skip
    return rows


def format_figures(doc: dict[str, Any]) -> list[str]:
    """The document's figures as the human table: one line per measure, the targets,
    then the closed-loop matrix."""
    cfg = doc["config"]

    def load(xs: list[float] | None) -> str:
        return " ".join(f"{x:.2f}" for x in xs) if xs else "-"

    lines = [
        f"onboard bench daemon: probe scenario {cfg['probe_scenario']}, runs {cfg['runs']}, "
        f"seeds {cfg['seeds']}, budget {cfg['budget_s']:g} s; load average "
        f"{load(cfg['load_average_start'])} at the start, {load(cfg['load_average_end'])} at "
        f"the end ({cfg['cpus']} CPUs)"
    ]
    rows = _figure_rows(doc)
    width = max(len(r[0]) for r in rows)
    vwidth = max(len(r[1]) for r in rows)
    lines += [f"{a:<{width}}  {b:>{vwidth}}  {c}".rstrip() for a, b, c in rows]
    lines.append("")
    for t in doc["targets"]:
        verdict = "not judged" if t["met"] is None else ("met" if t["met"] else "MISSED")
        lines.append(f"[{verdict}] {t['target']}: {_fmt(t['value'])}")
    cl = doc["closed_loop"]
    if cl is not None and cl["cases"]:
        lines += ["", _CASE_HEADER, *(_case_line(c) for c in cl["cases"])]
    return lines


def run(args: argparse.Namespace) -> int:
    names = _check_options(args)

    from tqdm import tqdm

    from onboard.console import emit_json, native_stdout_captured
    from onboard.obstruction.plan import load_scene

    load_start = _load_average()
    suite = _sim_hw_scenarios()
    with_world = suite is not None
    if not with_world:
        print("sim-hw is not installed: the closed-loop measures are left out", file=sys.stderr)
    else:
        names = [n for n in suite if n in names] + [n for n in names if n not in suite]
    counts = {n: len(load_scene(n).objects) for n in names}
    probe = max(names, key=lambda n: (counts[n], -names.index(n)))
    runs, seeds = args.runs, args.seeds
    matrix = [(n, s, mode) for n in names for s in range(seeds) for mode in (True, False)]
    # progress: start runs; throughput pairs; flood pairs (two variants); daemon recording
    # pairs; cases
    total = runs + 2 * runs + 4 * runs + (2 * runs + len(matrix) if with_world else 0)
    bar = tqdm(total=total, desc="daemon", file=sys.stderr)

    def tick() -> None:
        bar.update(1)

    tmp_root = Path(tempfile.mkdtemp(prefix="onboard-bench-daemon-"))
    try:
        with native_stdout_captured() as native:
            # 1 and 2: start to READY, memory
            bar.set_description("start to READY")
            starts = []
            for k in range(runs):
                d = tmp_root / f"start-{k}"
                d.mkdir()
                start = _start_run(probe, k, args.budget_s, d, with_world=with_world)
                # where the time goes: the interpreter alone, then with the daemon's imports
                start["python_s"] = _python_s("pass")
                start["imports_s"] = _python_s(_IMPORTS)
                starts.append(start)
                tick()
            # 3: validated and recorded messages per second
            bar.set_description("recording overhead")
            wire = _wire_messages(probe)
            _throughput_once(wire, min(args.messages, 2000), tmp_root, recorded=True)  # warm
            pairs = []
            for _ in range(runs):
                rec = _throughput_once(wire, args.messages, tmp_root, recorded=True)
                tick()
                plain = _throughput_once(wire, args.messages, tmp_root, recorded=False)
                tick()
                pairs.append((rec, plain))
            daemon_pairs: list[tuple[dict[str, Any], dict[str, Any]]] = []
            if with_world:
                rec_scenario = "two-boxes" if "two-boxes" in names else names[0]
                for k in range(runs):
                    on = _closed_loop_case(
                        rec_scenario,
                        k,
                        closed_loop=True,
                        recording=True,
                        budget_s=args.budget_s,
                        timeout_s=args.timeout_s,
                    )
                    tick()
                    off = _closed_loop_case(
                        rec_scenario,
                        k,
                        closed_loop=True,
                        recording=False,
                        budget_s=args.budget_s,
                        timeout_s=args.timeout_s,
                    )
                    tick()
                    daemon_pairs.append((on, off))
            # 4: planning under a flood
            bar.set_description("planning under a flood")
            flood = _flood_section(probe, args.iterations, args.flood_rate, runs, tmp_root, tick)
            # 5 and 6: the closed-loop matrix
            cases = []
            if with_world:
                bar.set_description("closed/open loop")
                for n, seed, closed in matrix:
                    bar.set_postfix_str(f"{n} seed {seed} {'closed' if closed else 'open'}")
                    cases.append(
                        _closed_loop_case(
                            n,
                            seed,
                            closed_loop=closed,
                            recording=True,
                            budget_s=args.budget_s,
                            timeout_s=args.timeout_s,
                        )
                    )
                    tick()
        for line in native:
            print(line, file=sys.stderr)
    finally:
        bar.close()
        shutil.rmtree(tmp_root, ignore_errors=True)

    doc = _document(args, names, probe, with_world, starts, pairs, daemon_pairs, flood, cases)
    doc["config"]["load_average_start"] = load_start
    doc["config"]["load_average_end"] = _load_average()
    doc["targets"] = _targets(doc, args.budget_s)
    if args.out is not None:
        Path(args.out).write_text(json.dumps(doc, indent=2) + "\n")
    if args.json:
        emit_json(doc)
    else:
        for line in format_figures(doc):
            print(line)
    return 0


def _load_average() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def _overhead(with_: float | None, without: float | None) -> float | None:
    """How much more time per unit ``with_`` takes than ``without`` (both rates)."""
    if not with_ or not without:
        return None
    return round(without / with_ - 1.0, 4)


def _document(
    args: argparse.Namespace,
    names: list[str],
    probe: str,
    with_world: bool,
    starts: list[dict[str, Any]],
    pairs: list[tuple[dict[str, Any], dict[str, Any]]],
    daemon_pairs: list[tuple[dict[str, Any], dict[str, Any]]],
    flood: dict[str, Any],
    cases: list[dict[str, Any]],
) -> dict[str, Any]:
    def mem(k: str, which: str) -> float | None:
        return _median([(s.get(k) or {}).get(which) for s in starts if s.get(k)])

    rec_rates = [r["msgs_per_s"] for r, _ in pairs]
    plain_rates = [p["msgs_per_s"] for _, p in pairs]
    per_pair = [_overhead(r["msgs_per_s"], p["msgs_per_s"]) for r, p in pairs]
    daemon = None
    if daemon_pairs:
        on = [a.get("work_cpu_ms_per_sim_s") for a, _ in daemon_pairs]
        off = [b.get("work_cpu_ms_per_sim_s") for _, b in daemon_pairs]
        mon, moff = _median(on), _median(off)
        daemon = {
            "scenario": daemon_pairs[0][0]["scenario"],
            "runs": [{"recorded": a, "plain": b} for a, b in daemon_pairs],
            "median_work_cpu_ms_per_sim_s_recorded": _round(mon, 3),
            "median_work_cpu_ms_per_sim_s_plain": _round(moff, 3),
            "overhead": None if not mon or not moff else round(mon / moff - 1.0, 4),
            "median_wall_per_sim_s_recorded": _round(
                _median([a.get("wall_per_sim_s") for a, _ in daemon_pairs])
            ),
            "median_wall_per_sim_s_plain": _round(
                _median([b.get("wall_per_sim_s") for _, b in daemon_pairs])
            ),
            "median_recording_bytes_per_sim_s": _round(
                _median(
                    [
                        a["recording_bytes"] / a["sim_s"]
                        for a, _ in daemon_pairs
                        if a.get("recording_bytes") is not None and a.get("sim_s")
                    ]
                ),
                1,
            ),
        }
    closed = [c for c in cases if c.get("mode") == "closed"]
    lat = [c.get("map_to_plan_s") for c in closed if c.get("map_to_plan_s") is not None]
    first_plan = None
    if with_world:
        first_plan = {
            "cases": len(lat),
            "median_map_to_plan_s": _round(_median(lat)),
            "max_map_to_plan_s": _round(max(lat) if lat else None),
            "median_blockage_to_plan_s": _round(
                _median([c.get("blockage_to_plan_s") for c in closed])
            ),
            "median_search_wall_s": _round(
                _median([(c.get("first_search") or {}).get("wall_s") for c in closed])
            ),
            "median_probe_s": _round(
                _median([(c.get("first_session_plan") or {}).get("probe_s") for c in closed])
            ),
            "median_session_plan_s": _round(
                _median([(c.get("first_session_plan") or {}).get("call_s") for c in closed])
            ),
            "target_s": round(args.budget_s + PLAN_LATENCY_MARGIN_S, 4),
        }
    return {
        "benchmark": "daemon",
        "config": {
            "scenarios": names,
            "probe_scenario": probe,
            "runs": args.runs,
            "seeds": args.seeds,
            "budget_s": args.budget_s,
            "timeout_s": args.timeout_s,
            "sim_limit_s": SIM_LIMIT_S,
            "sensing_range_m": SENSING_RANGE_M,
            "messages": args.messages,
            "iterations": args.iterations,
            "flood_rate_per_s": args.flood_rate,
            "sim_hw": with_world,
            "cpus": os.cpu_count(),
            "python": sys.version.split()[0],
        },
        "startup": {
            "runs": starts,
            "median_ready_s": _round(_median([s.get("ready_s") for s in starts])),
            "median_start_s": _round(_median([s.get("start_s") for s in starts])),
            "median_python_s": _round(_median([s.get("python_s") for s in starts])),
            "median_imports_s": _round(_median([s.get("imports_s") for s in starts])),
            "target_s": READY_TARGET_S,
        },
        "memory": {
            "median_vmrss_ready_mb": mem("memory_ready_mb", "VmRSS"),
            "median_vmhwm_ready_mb": mem("memory_ready_mb", "VmHWM"),
            "median_vmrss_plan_mb": mem("memory_plan_mb", "VmRSS"),
            "median_vmhwm_plan_mb": mem("memory_plan_mb", "VmHWM"),
            "target_mb": MEMORY_TARGET_MB,
        },
        "recording": {
            "messages": args.messages,
            "runs": [{"recorded": r, "plain": p} for r, p in pairs],
            "median_recorded_msgs_per_s": _round(_median(rec_rates), 1),
            "median_plain_msgs_per_s": _round(_median(plain_rates), 1),
            "overhead": _round(_median([x for x in per_pair if x is not None])),
            "median_bytes_per_message": _round(
                _median([r["bytes_per_message"] for r, _ in pairs]), 1
            ),
            "daemon": daemon,
            "target": RECORDING_TARGET,
        },
        "flood": flood,
        "first_plan": first_plan,
        "closed_loop": (
            {"cases": cases, "summary": summarise_cases(cases)} if with_world else None
        ),
    }


def register(subparsers: argparse._SubParsersAction) -> None:
    p = add_parser(
        subparsers,
        "daemon",
        __doc__,
        help="the daemon: start, memory, recording overhead, planning under a flood, "
        "closed against open loop (json)",
        epilog="example: onboard bench daemon --scenarios one-box,two-boxes --seeds 1 --runs 1",
    )
    p.add_argument(
        "--runs", type=int, default=3, help="repetitions of measures 1 to 4 (default %(default)s)"
    )
    p.add_argument(
        "--seeds",
        type=int,
        default=3,
        help="seeds per scenario and mode in the closed-loop matrix (default %(default)s)",
    )
    p.add_argument(
        "--scenarios",
        default=None,
        metavar="NAMES",
        help="comma-separated scenarios of the suite (default: all of them)",
    )
    p.add_argument(
        "--budget-s",
        type=float,
        default=2.0,
        metavar="S",
        help="the daemon's planning budget, wall s (default %(default)s)",
    )
    p.add_argument(
        "--timeout-s",
        type=float,
        default=120.0,
        metavar="S",
        help="wall seconds before a closed-loop case is given up (default %(default)s)",
    )
    p.add_argument(
        "--messages",
        type=int,
        default=30_000,
        metavar="N",
        help="messages per throughput run of measure 3 (default %(default)s)",
    )
    p.add_argument(
        "--iterations",
        type=int,
        default=40,
        metavar="N",
        help="iterations of the search planned under the flood (default %(default)s)",
    )
    p.add_argument(
        "--flood-rate",
        type=int,
        default=10_000,
        metavar="PER_S",
        help="messages per second the flood sends (default %(default)s)",
    )
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")
    p.add_argument(
        "--out", default=None, metavar="FILE", help="also write the JSON document to FILE"
    )
    p.set_defaults(func=run)
