"""Real ``python -m master`` / ``python -m slave`` processes on free 127.0.0.1 ports.

Every process runs in its own process group and is killed (group SIGKILL) when its
context exits or at interpreter exit, whatever happened in the test.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
CONFIG = str(ROOT / "configs" / "default.toml")
_LIVE: set[subprocess.Popen[bytes]] = set()


def _kill_all() -> None:
    for p in list(_LIVE):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(p.pid, signal.SIGKILL)


atexit.register(_kill_all)


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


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
