"""Real-process flights for the robustness tests (design §6): master, slave, relay, flooders.

Everything started here is a child process on 127.0.0.1 with free ports; :class:`Procs`
kills whatever is still alive (process group first, then the pid) in ``finally``.

Two ways to fly:

* :func:`fly_master` — the real ``python -m master --headless --spawn-slave`` with
  ``--impair`` (the master starts the user-space relay in between itself); the slave's pid
  is read from the master's stdout so it can be killed too.
* :func:`fly_chain` — our own chain: ``python -m slave``, ``python -m master`` (its ports
  set by ``--set link.*_port``), then ``python -m lab.netlab.relay`` on ports fixed in
  advance, and optionally a capture tee in this process (so genuine datagrams can be
  replayed). Starting the relay last makes ``outage AT`` independent of start-up time.

The scripted square is shortened by config (:data:`SHORT_SQUARE`: 1 m side, 1 m high,
~13 s) and the master is stopped by SIGINT 0.2 s after it logged the disarm's result (the
master has no "stop when the mission is over" option).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from tests.support.collisions import assert_no_collision

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable
RESULTS = ROOT / "build" / "robustness.json"

SHORT_SQUARE = (
    "pilot.square_side_m=1.0", "pilot.altitude_m=1.0", "pilot.speed_m_s=1.0",
    "pilot.corner_dwell_s=0.2", "pilot.climb_speed_m_s=1.0", "pilot.max_path_accel_m_s2=2.0",
)
#: Workspace box of configs/default.toml, V frame (y up): what the slave must stay in.
BOX_LO = (-4.0, 0.0, -4.0)
BOX_HI = (4.0, 3.0, 4.0)
KEY_ENV = "QUADTELE_ROBUSTNESS_KEY"
T = TypeVar("T")


_GIVEN: set[int] = set()  # ports handed out in this process (two flights may run at once)
_GIVEN_LOCK = threading.Lock()


def free_udp_ports(n: int) -> list[int]:
    """``n`` distinct free UDP ports on 127.0.0.1, none handed out before in this process
    (so two flights flown at once never share one)."""
    socks = []
    try:
        with _GIVEN_LOCK:
            while len(socks) < n:
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.bind(("127.0.0.1", 0))
                if s.getsockname()[1] in _GIVEN:
                    s.close()
                    continue
                socks.append(s)
            ports = [s.getsockname()[1] for s in socks]
            _GIVEN.update(ports)
        return ports
    finally:
        for s in socks:
            s.close()


# -- processes ------------------------------------------------------------------------------
class Proc:
    """A child process whose stdout/stderr lines are collected by two threads."""

    def __init__(self, name: str, argv: Sequence[str], *, env: dict[str, str] | None = None,
                 log_path: Path | None = None) -> None:
        self.name = name
        self.argv = list(argv)
        self.lines: list[tuple[float, str, str]] = []  # (monotonic, stream, line)
        self._cond = threading.Condition()
        self._log = log_path.open("w") if log_path else None
        self.t_start = time.monotonic()
        self.p = subprocess.Popen(self.argv, cwd=ROOT, text=True, stdin=subprocess.DEVNULL,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
                                  start_new_session=True)
        self.pid = self.p.pid
        self._threads = [threading.Thread(target=self._read, args=(f, tag), daemon=True)
                         for f, tag in ((self.p.stdout, "out"), (self.p.stderr, "err"))]
        for t in self._threads:
            t.start()

    def _read(self, f: Any, tag: str) -> None:
        for line in f:
            now = time.monotonic()
            with self._cond:
                self.lines.append((now, tag, line.rstrip("\n")))
                if self._log is not None:
                    self._log.write(f"{now - self.t_start:9.3f} {tag} {line}")
                self._cond.notify_all()

    def find(self, pattern: str) -> tuple[float, re.Match[str]] | None:
        rx = re.compile(pattern)
        with self._cond:
            for t, _, line in self.lines:
                m = rx.search(line)
                if m:
                    return t, m
        return None

    def last(self, pattern: str) -> str | None:
        """The newest line matching ``pattern`` so far (None: none yet)."""
        rx = re.compile(pattern)
        with self._cond:
            return next((line for _, _, line in reversed(self.lines) if rx.search(line)), None)

    def wait_for(self, pattern: str, timeout_s: float) -> tuple[float, re.Match[str]]:
        """First line matching ``pattern`` (already seen or to come), or AssertionError."""
        deadline = time.monotonic() + timeout_s
        while True:
            hit = self.find(pattern)
            if hit is not None:
                return hit
            if self.p.poll() is not None:
                time.sleep(0.2)  # let the readers finish
                hit = self.find(pattern)
                if hit is not None:
                    return hit
                raise AssertionError(f"{self.name} exited (rc {self.p.returncode}) before "
                                     f"{pattern!r}:\n{self.tail()}")
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"{self.name}: no {pattern!r} within {timeout_s} s:\n"
                                     f"{self.tail()}")
            with self._cond:
                self._cond.wait(min(left, 0.2))

    def tail(self, n: int = 40) -> str:
        with self._cond:
            return "\n".join(f"[{tag}] {line}" for _, tag, line in self.lines[-n:])

    def alive(self) -> bool:
        return self.p.poll() is None

    def interrupt(self, sig: int = signal.SIGINT) -> None:
        if self.p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.p.send_signal(sig)

    def wait(self, timeout_s: float) -> int | None:
        try:
            return self.p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def kill(self) -> None:
        if self.p.poll() is None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.pid, signal.SIGKILL)  # its own session: pid == pgid
            with contextlib.suppress(ProcessLookupError):
                self.p.kill()
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.p.wait(5)
        for t in self._threads:
            t.join(2)
        for f in (self.p.stdout, self.p.stderr):
            if f is not None:
                with contextlib.suppress(Exception):
                    f.close()
        if self._log is not None:
            with contextlib.suppress(Exception):
                self._log.close()


def _is_ours(pid: int, word: str) -> bool:
    try:
        return word in Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return False


class Procs:
    """Everything a test started; :meth:`kill_all` in ``finally`` (the conftest fixture)."""

    def __init__(self) -> None:
        self.procs: list[Proc] = []
        self.foreign: list[tuple[int, str]] = []  # pids started by our children (the slave)
        self.closers: list[Callable[[], object]] = []

    def start(self, name: str, argv: Sequence[str], **kw: Any) -> Proc:
        p = Proc(name, argv, **kw)
        self.procs.append(p)
        return p

    def adopt(self, pid: int, word: str) -> None:
        """A grandchild (e.g. the slave spawned by the master) to kill if still alive."""
        self.foreign.append((pid, word))

    def kill_all(self) -> None:
        for c in reversed(self.closers):
            with contextlib.suppress(Exception):
                c()
        for p in reversed(self.procs):
            p.kill()
        for pid, word in self.foreign:
            if _is_ours(pid, word):
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.kill(pid, signal.SIGKILL)


def with_own_procs(fly: Callable[[Procs, Path], T]) -> Callable[[Path], T]:
    """A flight job (:mod:`tests.support.pairs`) that kills what it started when it ends,
    not at the end of the module: a failed flight does not fly on beside the next one."""
    def job(tmp: Path) -> T:
        procs = Procs()
        try:
            return fly(procs, tmp)
        finally:
            procs.kill_all()
    return job


def rss_kb(pid: int) -> int:
    """VmRSS of ``pid`` from /proc/PID/status, in kB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError(f"no VmRSS for pid {pid}")


def wait_file(path: Path, pattern: str, timeout_s: float) -> None:
    """Until a line of the (growing) file ``path`` matches ``pattern``."""
    rx = re.compile(pattern)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with contextlib.suppress(OSError):
            if rx.search(path.read_text(errors="replace")):
                return
        time.sleep(0.1)
    raise AssertionError(f"no {pattern!r} in {path} within {timeout_s} s")


def udp_drops(port: int) -> int:
    """Kernel receive-buffer drops of the 127.0.0.1 UDP socket bound to ``port``."""
    want = f"0100007F:{port:04X}"
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        cols = line.split()
        if cols[1] == want:
            return int(cols[-1])
    raise AssertionError(f"no UDP socket on 127.0.0.1:{port} in /proc/net/udp")


# -- flights ---------------------------------------------------------------------------------
@dataclass
class Flight:
    summary: dict[str, Any]
    slave: dict[str, Any]
    relay: dict[str, Any] | None
    record: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    master: Proc | None = None
    wall_s: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)
    collisions_expected: bool = False

    def __post_init__(self) -> None:
        if not self.collisions_expected:  # an unexpected collision fails the flight
            assert_no_collision(self.slave, f"(stopped by {self.summary.get('stopped_by')})")

    @property
    def failsafe_events(self) -> int:
        """Failsafe transitions of the slave (the master counts the ones it saw)."""
        return sum(self.slave["failsafe_events"].values())


def _sets(items: Sequence[str]) -> list[str]:
    return [a for s in items for a in ("--set", s)]


DISARM_SETTLE_S = 0.2  # after the disarm's result: the slave's reports of its last ticks


def _stop_after_mission(master: Proc, *, min_elapsed_s: float, after_disarm_s: float,
                        timeout_s: float, during: Callable[[], None] | None = None) -> None:
    """Wait for ``command disarm`` (end of the square) and ``min_elapsed_s`` since start."""
    master.wait_for(r"link up after", 30)
    if during is not None:
        during()
    t_disarm, _ = master.wait_for(r"command disarm", timeout_s)
    # the disarm's result is the slave's last word on the mission: a moment after it
    # (its final reports) or, when no result comes, after_disarm_s after the command
    t_done = t_disarm + after_disarm_s
    while time.monotonic() < t_done:
        hit = master.find(r"the real drone: disarm done")
        if hit is not None:
            t_done = min(t_done, hit[0] + DISARM_SETTLE_S)
            break
        time.sleep(0.02)
    stop_at = max(t_done, master.t_start + min_elapsed_s)
    while time.monotonic() < stop_at:
        assert master.alive(), f"master died:\n{master.tail()}"
        time.sleep(0.05)


def fly_master(procs: Procs, tmp: Path, *, impair: str | None = None,
               impair_up: str | None = None, impair_down: str | None = None, seed: int = 1,
               pilot: str = "square", sets: Sequence[str] = SHORT_SQUARE,
               module: str = "master", record: bool = True, env: dict[str, str] | None = None,
               min_elapsed_s: float = 0.0, timeout_s: float = 60.0,
               during: Callable[[Proc], None] | None = None,
               stop_when: Callable[[Proc], None] | None = None,
               args: Sequence[str] = ()) -> Flight:
    """One flight with the master's own ``--spawn-slave`` and ``--impair``.

    By default the master is stopped 1 s after the end of the square; ``stop_when``
    replaces that wait (e.g. a hover stopped after a flood). ``during`` runs once the
    link is up. ``args``: more master options (e.g. ``--impair-schedule``).
    """
    m_port, s_port = free_udp_ports(2)
    summary_path = tmp / "master.json"
    argv = [PY, "-m", module, "--headless", "--spawn-slave", "--pilot", pilot,
            "--summary", str(summary_path), "--seed", str(seed)]
    for opt, val in (("--impair", impair), ("--impair-up", impair_up),
                     ("--impair-down", impair_down)):
        if val:
            argv += [opt, val]
    if record:
        argv += ["--record", str(tmp / "flight.mcap")]
    argv += list(args)
    argv += _sets([f"link.master_port={m_port}", f"link.slave_port={s_port}",
                   f'master.log_dir="{tmp}"', *sets])
    t0 = time.monotonic()
    master = procs.start("master", argv, env=env, log_path=tmp / "master.out")
    _, m = master.wait_for(r"master: slave started, pid (\d+)", 30)
    procs.adopt(int(m.group(1)), "slave")
    master.extra_ports = (m_port, s_port)  # type: ignore[attr-defined]
    master.slave_pid = int(m.group(1))  # type: ignore[attr-defined]
    if stop_when is not None:
        master.wait_for(r"link up after", 30)
        stop_when(master)
    else:
        _stop_after_mission(master, min_elapsed_s=min_elapsed_s, after_disarm_s=1.0,
                            timeout_s=timeout_s,
                            during=(lambda: during(master)) if during else None)
    master.interrupt()
    rc = master.wait(30)
    assert rc is not None, f"master did not stop within 30 s of SIGINT:\n{master.tail()}"
    wall = time.monotonic() - t0
    assert rc == 0, f"master exit code {rc}:\n{master.tail()}"
    summary = json.loads(summary_path.read_text())
    slave = summary.get("slave")
    assert slave, f"no slave summary in the master's summary:\n{master.tail()}"
    rec = _read_record(tmp / "flight.mcap") if record else {}
    return Flight(summary, slave, summary.get("relay"), rec, master, wall)


def _read_record(path: Path) -> dict[str, list[dict[str, Any]]]:
    from master.record.recorder import read_log

    return read_log(path)


class CaptureTee:
    """UDP forwarder in this process: master → tee → relay; keeps copies for replay.

    ``first`` keeps the first N datagrams, ``recent`` the last N (a deque).
    """

    def __init__(self, forward_to: int, keep: int = 200) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.dest = ("127.0.0.1", forward_to)
        self.first: list[bytes] = []
        self.recent: deque[bytes] = deque(maxlen=keep)
        self.keep = keep
        self.forwarded = 0
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, name="tee", daemon=True)
        self._t.start()

    def _run(self) -> None:
        out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            while not self._stop.is_set():
                try:
                    data = self.sock.recv(65535)
                except (TimeoutError, BlockingIOError):
                    continue
                except OSError:
                    break
                with contextlib.suppress(OSError):
                    out.sendto(data, self.dest)
                with self.lock:
                    self.forwarded += 1
                    if len(self.first) < self.keep:
                        self.first.append(data)
                    self.recent.append(data)
        finally:
            out.close()

    def close(self) -> None:
        self._stop.set()
        self._t.join(2)
        self.sock.close()


class RelayCli:
    """``python -m lab.netlab.relay`` on fixed ports (chosen before the ends start), so it
    can be started *after* master and slave: the outage clock (relay start) then no longer
    includes their variable start-up (numba warm-up of several seconds on a loaded box).
    """

    def __init__(self, procs: Procs, *, listen_master: int, listen_slave: int,
                 to_master: int, to_slave: int, impair_up: str, impair_down: str, seed: int,
                 log_path: Path | None = None) -> None:
        self.proc = procs.start("relay", [
            PY, "-m", "lab.netlab.relay", "--listen-master", str(listen_master),
            "--listen-slave", str(listen_slave), "--to-master", str(to_master),
            "--to-slave", str(to_slave), "--impair-up", impair_up or "none",
            "--impair-down", impair_down or "none", "--seed", str(seed), "--json",
            "--stats-every", "1", "--priority", "high"], log_path=log_path)
        t, _ = self.proc.wait_for(r'"event": "ready"', 30)
        self.t_ready = t

    def stop(self) -> dict[str, Any]:
        self.proc.interrupt(signal.SIGTERM)
        assert self.proc.wait(10) == 0, f"relay did not stop cleanly:\n{self.proc.tail()}"
        _, m = self.proc.wait_for(r'^(\{"event": "final".*)$', 5)
        final = json.loads(m.group(1))
        final.pop("event", None)
        return final


def fly_chain(procs: Procs, tmp: Path, *, impair_up: str = "", impair_down: str = "",
              seed: int = 1, sets: Sequence[str] = SHORT_SQUARE, key: bytes | None = None,
              module: str = "master", tee: bool = False,
              during: Callable[[dict[str, Any]], None] | None = None,
              timeout_s: float = 60.0, min_elapsed_s: float = 0.0) -> Flight:
    """Our own chain: slave ← relay ← [tee ←] master, and slave → relay → master.

    Start order: slave (until ready), master (until its loop runs), then the relay CLI on
    ports fixed in advance — so relay time 0 (the base of ``outage AT``) is ~0.3 s before
    the link comes up, whatever the start-up cost of the two ends. ``during(ctx)`` runs
    once the link is up (``ctx``: ports, tee, key, processes). At the end the relay is
    stopped *first*, so both ends have drained all it delivered before they summarise
    (exact reject accounting).
    """
    m_port, s_port, r_m, r_s = free_udp_ports(4)
    env = {KEY_ENV: key.decode()} if key else {}
    keyset = [f'link.hmac_key_env="{KEY_ENV}"'] if key else []
    t0 = time.monotonic()
    slave_summary = tmp / "slave.json"
    slave = procs.start("slave", [
        PY, "-m", "slave", "--summary", str(slave_summary),
        *_sets([f"link.slave_port={s_port}", f"link.master_port={r_s}", *keyset])],
        env=env, log_path=tmp / "slave.out")
    slave.wait_for(r"slave ready", 60)
    capture = CaptureTee(r_m) if tee else None
    if capture is not None:
        procs.closers.append(capture.close)
    summary_path = tmp / "master.json"
    master = procs.start("master", [
        PY, "-m", module, "--headless", "--pilot", "square", "--summary", str(summary_path),
        "--record", str(tmp / "flight.mcap"),
        *_sets([f"link.master_port={m_port}",
                f"link.slave_port={capture.port if capture else r_m}",
                f'master.log_dir="{tmp}"', *keyset, *sets])], env=env,
        log_path=tmp / "master.out")
    master.wait_for(r"^master: pilot ", 60)
    relay = RelayCli(procs, listen_master=r_m, listen_slave=r_s, to_master=m_port,
                     to_slave=s_port, impair_up=impair_up, impair_down=impair_down, seed=seed,
                     log_path=tmp / "relay.out")
    ctx = {"master_port": m_port, "slave_port": s_port, "tee": capture, "key": key,
           "master": master, "slave": slave, "relay": relay}
    _stop_after_mission(master, min_elapsed_s=0.0, after_disarm_s=1.0, timeout_s=timeout_s,
                        during=(lambda: during(ctx)) if during else None)
    while time.monotonic() < relay.t_ready + min_elapsed_s:
        time.sleep(0.05)
    final = relay.stop()
    time.sleep(0.3)  # both ends poll every 2-10 ms: everything delivered is now counted
    master.interrupt()
    slave.interrupt(signal.SIGTERM)
    rc_m, rc_s = master.wait(30), slave.wait(30)
    wall = time.monotonic() - t0
    assert rc_m == 0, f"master exit code {rc_m}:\n{master.tail()}"
    assert rc_s == 0, f"slave exit code {rc_s}:\n{slave.tail()}"
    summary = json.loads(summary_path.read_text())
    sl = json.loads(slave_summary.read_text())
    return Flight(summary, sl, final, _read_record(tmp / "flight.mcap"), master, wall,
                  extra={"tee_forwarded": capture.forwarded if capture else None,
                         "relay_t0": relay.t_ready})


# -- results table ---------------------------------------------------------------------------
def _clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    return v


_LOCK = threading.Lock()


def record_row(row: dict[str, Any]) -> None:
    """Replace this scenario's row in build/robustness.json (one row per scenario)."""
    with _LOCK:
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        rows: list[dict[str, Any]] = []
        if RESULTS.exists():
            with contextlib.suppress(json.JSONDecodeError, OSError):
                rows = json.loads(RESULTS.read_text()).get("rows", [])
        rows = [r for r in rows if r.get("scenario") != row["scenario"]] + [_clean(row)]
        rows.sort(key=lambda r: r["scenario"])
        tmp = RESULTS.with_suffix(".tmp")
        tmp.write_text(json.dumps({"rows": rows}, indent=1) + "\n")
        tmp.replace(RESULTS)
    print("\nrobustness row:", json.dumps(_clean(row)))


def flight_row(scenario: str, impairment: str, f: Flight, **more: Any) -> dict[str, Any]:
    s, sl, r = f.summary, f.slave, f.relay or {}
    up, down = r.get("up", {}), r.get("down", {})

    def dropped(d: dict[str, Any]) -> int | None:
        return (d["lost"] + d["outage"] + d["overflow"]) if d else None

    return {
        "scenario": scenario,
        "impairment": impairment,
        "rms_position_error_m": s.get("rms_position_error_m"),
        "max_position_error_m": s.get("max_position_error_m"),
        "failsafe_events": sum(sl["failsafe_events"].values()),
        "failsafe_kinds": sl.get("failsafe_events"),
        "failsafe_seen_by_master": s.get("failsafe_events"),
        "rejected_slave": sl.get("refs_rejected"),
        "rejected_slave_by_reason": sl.get("rejected_by_reason"),
        "rejected_master": s.get("datagrams_rejected_master"),
        "rejected_master_by_reason": s.get("rejected_by_reason"),
        "refs_sent": s.get("refs_sent"),
        "refs_accepted_by_slave": sl.get("refs_accepted"),
        "states_received_by_master": s.get("states_received"),
        "relay_up_in_out_dropped": [up.get("received"), up.get("sent"), dropped(up)] if up
        else None,
        "relay_down_in_out_dropped": [down.get("received"), down.get("sent"), dropped(down)]
        if down else None,
        "relay_up_delay_ms_mean_p99": [up.get("delay_mean_ms"), up.get("delay_p99_ms")]
        if up else None,
        "link_rtt_ms_p50": s.get("link_rtt_ms_p50"),
        "mission_done": s.get("mission_done"),
        "slave_final_mode": sl.get("final_mode"),
        "slave_overruns": sl.get("overruns"),
        "flight_wall_s": round(f.wall_s, 1),
        **more,
    }


def in_box(p: Sequence[float], tol: float = 1e-3) -> bool:
    return all(lo - tol <= v <= hi + tol for v, lo, hi in zip(p, BOX_LO, BOX_HI, strict=True))
