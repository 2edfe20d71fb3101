"""Real ``python -m master`` / ``python -m slave`` processes on free 127.0.0.1 ports.

Every process runs in its own process group and is killed (group SIGKILL) when its
context exits or at interpreter exit, whatever happened in the test.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tests.support.virtual_pad import ATTACH_VIRTUAL_PAD

ROOT = Path(__file__).resolve().parents[2]
CONFIG = str(ROOT / "configs" / "default.toml")
_LIVE: set[subprocess.Popen[bytes]] = set()


def _kill_all() -> None:
    for p in list(_LIVE):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(p.pid, signal.SIGKILL)


atexit.register(_kill_all)


_GIVEN: set[tuple[int, int]] = set()  # (kind, port) handed out: two flights may run at once
_GIVEN_LOCK = threading.Lock()


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A free 127.0.0.1 port of ``kind``, never one handed out before in this process (so
    two flights flown at once never share a port)."""
    with _GIVEN_LOCK:
        while True:
            with socket.socket(socket.AF_INET, kind) as s:
                s.bind(("127.0.0.1", 0))
                port = int(s.getsockname()[1])
            if (kind, port) not in _GIVEN:
                _GIVEN.add((kind, port))
                return port


class Ports:
    """A fresh set of link ports (UDP master/slave, Zenoh TCP) and a UI port."""

    def __init__(self) -> None:
        self.master = free_port()
        self.slave = free_port()
        while self.slave == self.master:
            self.slave = free_port()
        self.zenoh = free_port(socket.SOCK_STREAM)
        self.ui = free_port(socket.SOCK_STREAM)

    def sets(self, log_dir: Path | None = None) -> list[str]:
        out = [f"link.master_port={self.master}", f"link.slave_port={self.slave}",
               f"link.zenoh_port={self.zenoh}", f"ui.port={self.ui}"]
        if log_dir is not None:
            out.append(f'master.log_dir="{log_dir}"')
        return out


#: A shorter monitoring task for the tests: 1.5 m square at 1.2 m, faster legs.
SHORT_SQUARE = ["pilot.square_side_m=1.5", "pilot.altitude_m=1.2", "pilot.speed_m_s=1.5",
                "pilot.max_path_accel_m_s2=1.2", "pilot.corner_dwell_s=0.2"]


def set_args(sets: Sequence[str]) -> list[str]:
    return [a for s in sets for a in ("--set", s)]


class Proc:
    """A child process in its own group; ``stop()`` = SIGINT then kill; always reaped."""

    def __init__(self, args: Sequence[str], *, env: dict[str, str] | None = None,
                 log: Path | None = None) -> None:
        self.args = list(args)
        self.env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy",
                    **(env or {})}
        self.log = log
        self.proc: subprocess.Popen[bytes] | None = None
        self._fh: Any = None

    def start(self) -> Proc:
        self._fh = self.log.open("wb") if self.log else subprocess.DEVNULL
        self.proc = subprocess.Popen(self.args, cwd=ROOT, env=self.env,
                                     stdout=self._fh, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        _LIVE.add(self.proc)
        return self

    def __enter__(self) -> Proc:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.kill()

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def wait(self, timeout_s: float) -> int:
        assert self.proc is not None
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(f"{self.args[:3]} did not finish in {timeout_s} s\n"
                                 f"{self.output()[-3000:]}") from None

    def signal(self, sig: int) -> None:
        if self.alive():
            assert self.proc is not None
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, sig)

    def stop(self, timeout_s: float = 10.0) -> int | None:
        """SIGINT, wait; then SIGKILL."""
        if self.proc is None:
            return None
        self.signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
        return self.proc.returncode

    def kill(self) -> None:
        if self.proc is None:
            return
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=10)
        _LIVE.discard(self.proc)
        if self._fh not in (None, subprocess.DEVNULL):
            self._fh.close()
            self._fh = None

    def output(self) -> str:
        if self.log is None or not self.log.exists():
            return ""
        return self.log.read_text(errors="replace")


def master_cmd(tmp: Path, ports: Ports, *args: str, sets: Sequence[str] = ()) -> list[str]:
    return [sys.executable, "-m", "master", "--config", CONFIG, "--headless",
            *set_args([*ports.sets(tmp), *sets]), *args]


def slave_cmd(ports: Ports, summary: Path, *args: str, sets: Sequence[str] = ()) -> list[str]:
    return [sys.executable, "-m", "slave", "--config", CONFIG, "--summary", str(summary),
            *set_args([*ports.sets()[:3], *sets]), *args]


def read_json(path: Path) -> dict[str, Any]:
    return json.loads(path.read_text())


def wait_for(pred: Any, timeout_s: float, step_s: float = 0.05) -> bool:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(step_s)
    return bool(pred())


def stop_after_disarm(m: Proc, timeout_s: float, after_s: float = 1.0) -> int:
    """Wait until the master sent the disarm (the square is flown and the slave is down),
    then 0.2 s after its result (at most ``after_s`` after it) for the slave's last
    reports, then SIGINT it (it stops its slave and
    writes the summaries); its exit code. A master that stops by itself first (its
    ``--duration``) ends the wait."""
    ok = wait_for(lambda: "command disarm" in m.output() or not m.alive(), timeout_s, 0.1)
    assert ok, f"no disarm within {timeout_s} s\n{m.output()[-3000:]}"
    # a moment after the disarm's result (the slave's last reports), or after_s if none
    if wait_for(lambda: "the real drone: disarm done" in m.output() or not m.alive(),
                after_s, 0.02):
        time.sleep(0.2)
    m.signal(signal.SIGINT)
    return m.wait(30)


# -- aggressive-pilot flights (tests/system/test_envelope_flights.py) ----------------------

def wait_log(path: str | Path, text: str, timeout_s: float, step_s: float = 0.05) -> bool:
    """Until the (growing) file ``path`` contains ``text``; False after ``timeout_s``.
    The driver scripts (which run a master in their own process) call it too."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            with open(path, errors="replace") as fh:
                if text in fh.read():
                    return True
        except FileNotFoundError:
            pass
        time.sleep(step_s)
    return False


def joystick_axis_values(sticks: Sequence[float], axes: Sequence[int],
                         invert: Sequence[bool], dead_zone: float) -> dict[int, int]:
    """SDL axis values (int16) that :func:`master.pilots.joystick.map_sticks` turns back into
    ``sticks`` = (roll, pitch, yaw, thrust): the inverse of its invert flags, of the
    pitch sign (pilot forward = −θ) and of the dead-zone rescaling."""
    roll, pitch, yaw, thrust = (float(v) for v in sticks)
    vals = (roll, -pitch, yaw, thrust)  # map_sticks: pitch = −forward
    out: dict[int, int] = {}
    for ax, inv, v in zip(axes, invert, vals, strict=True):
        v = -v if inv else v
        a = 0.0 if v == 0.0 else (1.0 if v > 0 else -1.0) * (dead_zone + abs(v) * (1 - dead_zone))
        out[int(ax)] = max(-32768, min(32767, round(a * 32767)))
    return out


#: ``python driver.py <master args>``: SDL's virtual joystick flown by the seeded beginner
#: (common/sim/beginner.py) inside a real master process. Environment:
#: QUADTELE_MASTER_LOG, QUADTELE_SLAVE_LOG (the log files it watches),
#: QUADTELE_BEGINNER_SEED, QUADTELE_BEGINNER_FLY_S, QUADTELE_DRIVER_OUT (a JSON timeline
#: it writes), QUADTELE_SLAVE_EXTRA_SETS (";"-separated --set overrides given to the
#: spawned slave only).
#: Timeline: link up → arm → take-off → the slave reports flying → 1 s → the beginner
#: for QUADTELE_BEGINNER_FLY_S on all four sticks → sticks centred 2 s → Land → the slave
#: reports landed → 1.5 s → SIGINT to its own process (the master stops the slave).
BEGINNER_DRIVER = r'''
import ctypes, glob, json, os, signal, sys, threading, time
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
import pygame
from common.config import ConfigFile
from common.sim.beginner import BeginnerPilot
from master.pilots.joystick import JoystickConfig
from tests.support.processes import joystick_axis_values, wait_log

extra = [s for s in os.environ.get("QUADTELE_SLAVE_EXTRA_SETS", "").split(";") if s]
if extra:  # the slave alone gets these overrides (e.g. its own Zenoh port behind a proxy)
    import master.spawn as _spawn
    _init = _spawn.SlaveProcess.__init__
    def _patched(self, *a, overrides=None, **k):
        _init(self, *a, overrides=[*(overrides or []), *extra], **k)
    _spawn.SlaveProcess.__init__ = _patched

cfg_path = sys.argv[sys.argv.index("--config") + 1]
jcfg = JoystickConfig.from_section(ConfigFile.load(cfg_path).section("joystick",
                                                                     required=False))
pilot = BeginnerPilot(int(os.environ["QUADTELE_BEGINNER_SEED"]),
                      float(os.environ.get("QUADTELE_BEGINNER_FLY_S", "60")))

''' + ATTACH_VIRTUAL_PAD + r'''
for a in range(6):  # a game controller's triggers rest at -32768: centre every axis
    sdl.SDL_JoystickSetVirtualAxis(ptr, a, 0)
B = jcfg.buttons
timeline = {}

def mark(name):
    timeline[name] = time.monotonic()
    with open(os.environ["QUADTELE_DRIVER_OUT"], "w") as fh:
        json.dump(timeline, fh)

def press(b):
    sdl.SDL_JoystickSetVirtualButton(ptr, b, 1); time.sleep(0.3)
    sdl.SDL_JoystickSetVirtualButton(ptr, b, 0)

def set_sticks(values, last):
    ax = joystick_axis_values(values, jcfg.axes, jcfg.invert, jcfg.dead_zone)
    for a, v in ax.items():
        if last.get(a) != v:
            sdl.SDL_JoystickSetVirtualAxis(ptr, a, v)
    return ax

def script():
    try:
        if not wait_log(os.environ["QUADTELE_MASTER_LOG"], "link up after", 60):
            mark("no_link"); return
        mark("link_up"); time.sleep(0.5)
        press(B["arm"]); mark("arm"); time.sleep(0.5)
        press(B["takeoff"]); mark("takeoff")
        if not wait_log(os.environ["QUADTELE_SLAVE_LOG"], "-> flying", 30):
            mark("no_flying"); return
        time.sleep(1.0)
        t0 = time.monotonic(); mark("beginner_start")
        last = {}
        while (t := time.monotonic() - t0) < pilot.duration_s:
            last = set_sticks(pilot.values_at(t), last)
            time.sleep(0.002)
        set_sticks((0.0, 0.0, 0.0, 0.0), last); mark("beginner_end")
        time.sleep(2.0)
        press(B["land"]); mark("land")
        if wait_log(os.environ["QUADTELE_SLAVE_LOG"], "-> landed", 40):
            mark("landed"); time.sleep(1.5)
    finally:
        mark("stop")
        os.kill(os.getpid(), signal.SIGINT)

threading.Thread(target=script, daemon=True).start()
from master.__main__ import main
sys.exit(main(sys.argv[1:]))
'''


class TcpDelayProxy:
    """Delay on a TCP stream (Zenoh's link), the way the UDP relay delays datagrams.

    The user-space relay (:mod:`lab.netlab.relay`) is UDP only and this machine's
    kernel has no ``sch_netem``, so Zenoh's TCP link gets this proxy in the test process:
    it accepts on 127.0.0.1:``listen_port``, connects to 127.0.0.1:``target_port`` and
    forwards every chunk read in either direction after the delay that
    :class:`lab.netlab.impairment.ImpairmentEngine` draws for it (``delay D J`` only).
    A byte stream cannot reorder: a chunk leaves at max(its drawn time, the previous
    chunk's departure), so jitter shows as extra delay (head-of-line blocking), as TCP
    over a jittery netem link does. ``stats()``: chunks and applied delays per direction.
    """

    def __init__(self, listen_port: int, target_port: int, impair: str, seed: int = 0
                 ) -> None:
        from lab.netlab.impairment import Impairment

        self.imp = Impairment.parse(impair)
        others = (self.imp.loss, self.imp.duplicate, self.imp.reorder, self.imp.corrupt,
                  self.imp.rate_bps, self.imp.gemodel, self.imp.outages)
        if any(others):
            raise ValueError(f"TcpDelayProxy applies delay and jitter only, got {impair!r}")
        self.listen_port, self.target_port, self.seed = listen_port, target_port, seed
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._delays: dict[str, list[float]] = {"up": [], "down": []}
        self._socks: list[socket.socket] = []
        self._threads: list[threading.Thread] = []
        self._t0 = time.monotonic()
        self._conn = 0

    def __enter__(self) -> TcpDelayProxy:
        ls = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        ls.bind(("127.0.0.1", self.listen_port))
        ls.listen(4)
        ls.settimeout(0.2)
        self._socks.append(ls)
        self._spawn(self._accept, ls)
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        for s in self._socks:
            with contextlib.suppress(OSError):
                s.close()
        for th in self._threads:
            th.join(2.0)

    def _spawn(self, fn: Any, *args: Any) -> None:
        th = threading.Thread(target=fn, args=args, daemon=True)
        th.start()
        self._threads.append(th)

    def _accept(self, ls: socket.socket) -> None:
        from lab.netlab.impairment import ImpairmentEngine

        while not self._stop.is_set():
            try:
                a, _ = ls.accept()
            except (TimeoutError, OSError):
                continue
            try:
                b = socket.create_connection(("127.0.0.1", self.target_port), timeout=1.0)
            except OSError:  # the listener is not up yet: Zenoh retries the connect
                a.close()
                continue
            for s in (a, b):
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                s.settimeout(None)
            self._socks += [a, b]
            self._conn += 1
            for name, src, dst in (("up", a, b), ("down", b, a)):
                eng = ImpairmentEngine(self.imp, seed=self.seed * 1000 + self._conn * 2
                                       + (name == "down"))
                self._spawn(self._pump, name, src, dst, eng)

    def _pump(self, name: str, src: socket.socket, dst: socket.socket, eng: Any) -> None:
        import collections

        queue: collections.deque[tuple[float, bytes]] = collections.deque()
        cv = threading.Condition()
        closed = threading.Event()

        def sender() -> None:
            while True:
                with cv:
                    while not queue and not closed.is_set() and not self._stop.is_set():
                        cv.wait(0.1)
                    if not queue:
                        if closed.is_set() or self._stop.is_set():
                            break
                        continue
                    when, data = queue[0]
                left = when - time.monotonic()
                if left > 0:
                    time.sleep(left)
                with cv:
                    queue.popleft()
                try:
                    dst.sendall(data)
                except OSError:
                    break
            with contextlib.suppress(OSError):
                dst.shutdown(socket.SHUT_WR)

        self._spawn(sender)
        last = -math.inf
        while not self._stop.is_set():
            try:
                data = src.recv(65536)
            except OSError:
                break
            if not data:
                break
            now = time.monotonic()
            deps = eng.submit(now - self._t0, data)
            when = max(self._t0 + deps[0].time_s, last) if deps else max(now, last)
            last = when
            with self._lock:
                self._delays[name].append(when - now)
            with cv:
                queue.append((when, data))
                cv.notify()
        closed.set()
        with cv:
            cv.notify()

    def stats(self) -> dict[str, dict[str, float | int | None]]:
        """Per direction: chunks forwarded, mean / p50 / max applied delay (ms)."""
        out: dict[str, dict[str, float | int | None]] = {}
        with self._lock:
            for name, d in self._delays.items():
                s = sorted(d)
                out[name] = {
                    "chunks": len(s),
                    "delay_ms_mean": round(1e3 * sum(s) / len(s), 2) if s else None,
                    "delay_ms_p50": round(1e3 * s[len(s) // 2], 2) if s else None,
                    "delay_ms_max": round(1e3 * s[-1], 2) if s else None,
                }
        out["connections"] = {"count": self._conn}
        return out
