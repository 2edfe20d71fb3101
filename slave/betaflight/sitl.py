"""The Betaflight SITL process and its sockets, all inside the slave's namespace.

:class:`Sitl` starts ``betaflight_4.6.0_SITL`` in a per-run folder (its ``eeprom.bin``
lives there) inside a :class:`~slave.betaflight.netns.Namespace`, configures it through
its own CLI on TCP 5761 (``save`` ends the process, so it is started again with the saved
settings) and then opens, inside the namespace:

* UDP out to 127.0.0.1:9003 (``fdm_packet``, one per physics step);
* UDP in on 127.0.0.1:9002 (``servo_packet``: the four motor values);
* TCP 127.0.0.1:5761: MSP (:class:`~slave.betaflight.transport.MspPort`), which is what
  a companion computer has on a real board's UART.

The process is stopped by its PID, never by name (several SITLs may run on a machine).
"""

from __future__ import annotations

import ctypes
import logging
import signal
import socket
import subprocess
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from slave.betaflight.netns import Namespace
from slave.betaflight.transport import MspPort

log = logging.getLogger(__name__)

FDM_PORT = 9003
SERVO_PORT = 9002
MSP_TCP_PORT = 5761
#: what the firmware logs when it binds that port, followed by "\n" or by " failed!!"
_BIND_LOG = f"bind port {MSP_TCP_PORT} for UART1".encode()
LOCAL = "127.0.0.1"


_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """In the child before exec: SIGKILL when the slave dies, however it dies (a killed
    slave would otherwise leave the SITL running; the flag survives exec of `ip netns
    exec`, `stdbuf` and the firmware, none of them set-uid)."""
    ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)


class SitlError(RuntimeError):
    """The SITL did not start, answer or take its configuration."""


class SitlBindError(SitlError):
    """This start's firmware could not bind its TCP port ("bind port 5761 for UART1
    failed!!"): it will never serve MSP; a fresh start may."""


class Sitl:
    """One SITL process in ``ns``; :meth:`close` stops it (by PID) and closes sockets."""

    def __init__(self, binary: Path, run_dir: Path, ns: Namespace) -> None:
        if not binary.is_file():
            raise SitlError(f"no Betaflight SITL at {binary}: run `make betaflight-sitl`")
        self.binary, self.run_dir, self.ns = binary, run_dir, ns
        run_dir.mkdir(parents=True, exist_ok=True)
        self.proc: subprocess.Popen[bytes] | None = None
        self.fdm: socket.socket | None = None
        self.servo: socket.socket | None = None
        self.msp: MspPort | None = None
        self._log_offset = 0

    # -- process ---------------------------------------------------------------------
    def start(self) -> None:
        log_path = self.run_dir / "sitl.log"
        self._log_offset = log_path.stat().st_size if log_path.exists() else 0
        log_file = open(log_path, "ab")  # the child keeps it
        self.proc = subprocess.Popen(self.ns.argv("stdbuf", "-oL", str(self.binary)),
                                     cwd=self.run_dir,
                                     stdout=log_file, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)
        log_file.close()
        log.info("betaflight: SITL pid %d in %s, folder %s", self.proc.pid, self.ns.name,
                 self.run_dir)

    def stop_process(self, timeout_s: float = 3.0) -> int | None:
        p = self.proc
        if p is None:
            return None
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(timeout_s)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout_s)
        self.proc = None
        return p.returncode

    def wait_exit(self, timeout_s: float) -> bool:
        if self.proc is None:
            return True
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return False
        self.proc = None
        return True

    # -- sockets ---------------------------------------------------------------------
    def open_udp(self) -> None:
        with self.ns.inside():
            self.fdm = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.servo = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.fdm.connect((LOCAL, FDM_PORT))
        self.servo.bind((LOCAL, SERVO_PORT))
        self.servo.setblocking(False)

    def _listening(self) -> bool:
        """This start's firmware has opened its TCP port (its log says so); raises
        :class:`SitlBindError` when its log says it could not."""
        with open(self.run_dir / "sitl.log", "rb") as fh:
            fh.seek(self._log_offset)
            text = fh.read()
        if _BIND_LOG + b" failed" in text:
            raise SitlBindError(f"the SITL could not bind its TCP port {MSP_TCP_PORT}; see "
                                f"{self.run_dir}/sitl.log")
        return _BIND_LOG + b"\n" in text

    def connect_msp(self, timeout_s: float = 5.0) -> MspPort:
        deadline = time.monotonic() + timeout_s
        # connect once the firmware listens: a connection made earlier was seen to be
        # accepted by the kernel and never by the SITL (its CLI then never answered)
        while not self._listening() and time.monotonic() < deadline:
            time.sleep(0.02)
        while True:
            try:
                with self.ns.inside():
                    s = socket.create_connection((LOCAL, MSP_TCP_PORT), timeout=1.0)
                break
            except OSError as exc:
                if time.monotonic() > deadline:
                    raise SitlError(f"the SITL's TCP port {MSP_TCP_PORT} did not answer in "
                                    f"{timeout_s:g} s ({exc}); see {self.run_dir}/sitl.log"
                                    ) from None
                time.sleep(0.1)
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.msp = MspPort.over_socket(s)
        return self.msp

    def send_fdm(self, packet: bytes) -> None:
        assert self.fdm is not None
        try:
            self.fdm.send(packet)
        except OSError:  # nobody listening yet (ECONNREFUSED on a connected UDP socket)
            pass

    def latest_motors(self) -> bytes | None:
        """The newest servo_packet waiting (older ones dropped), or None."""
        assert self.servo is not None
        last = None
        while True:
            try:
                last = self.servo.recv(64)
            except (BlockingIOError, InterruptedError):
                return last

    def close_sockets(self) -> None:
        for s in (self.fdm, self.servo):
            if s is not None:
                s.close()
        if self.msp is not None:
            self.msp.close()
        self.fdm = self.servo = None
        self.msp = None

    def close(self) -> None:
        self.close_sockets()
        self.stop_process()

    # -- configuration ---------------------------------------------------------------
    def configure(self, lines: Sequence[str], keep_alive: Callable[[], None],
                  attempts: int = 3) -> str:
        """Enter the CLI, send ``lines`` then ``save`` (which ends the process), start
        it again; ``keep_alive()`` is called meanwhile (the firmware wants FDM packets).
        Returns the CLI's text. A session the firmware did not answer (seen: a first
        connection accepted by the kernel but never by the SITL, so nothing was saved and
        it booted on its defaults) is tried again on a fresh start, ``attempts`` times."""
        for attempt in range(1, attempts + 1):
            text = self._cli_session(lines, keep_alive)
            if text is not None:
                self.start()
                return text
            log.warning("betaflight: the SITL's CLI did not answer (attempt %d of %d); "
                        "starting it again", attempt, attempts)
            self.close()
            self.start()
            time.sleep(0.2)
            self.open_udp()
        raise SitlError(f"the SITL's CLI did not answer in {attempts} attempts; "
                        f"see {self.run_dir}/sitl.log")

    def _saves(self) -> int:
        return (self.run_dir / "sitl.log").read_text(errors="replace").count(
            "saved 'eeprom.bin'")

    def _cli_session(self, lines: Sequence[str], keep_alive: Callable[[], None]
                     ) -> str | None:
        """One CLI session ending in ``save``; None when the firmware never answered or
        could not bind its port (make test once saw that on a first start in a fresh
        namespace)."""
        try:
            port = self.connect_msp()
        except SitlBindError as exc:
            log.warning("betaflight: %s", exc)
            return None
        text = port.cli(list(lines), keep_alive)
        if "CLI" not in text or "set to" not in text:
            self.close_sockets()
            return None
        saves = self._saves()
        # `save` writes eeprom.bin and ends the process. Close our end first: the side
        # that closes first keeps the port in TIME_WAIT, and the SITL binds 5761 without
        # SO_REUSEADDR ("bind port 5761 for UART1 failed!!" on the next start otherwise).
        port.write(b"save\r\n")
        time.sleep(0.05)
        port.close()
        self.msp = None
        deadline = time.monotonic() + 5.0
        while not self.wait_exit(0.01):
            keep_alive()
            if time.monotonic() > deadline:
                # seen on a loaded machine: eeprom.bin written, then the reset hangs
                if self._saves() <= saves:
                    raise SitlError("the SITL neither saved eeprom.bin nor exited after "
                                    f"`save`; see {self.run_dir}/sitl.log")
                log.warning("betaflight: SITL saved its settings but did not exit; stopping it")
                self.stop_process()
                break
        self.close_sockets()
        lines_out = text.splitlines()
        for i, ln in enumerate(lines_out):
            if any(bad in ln for bad in ("Invalid", "ERROR", "Unknown command")):
                cmd = next((c for c in reversed(lines_out[:i]) if c.startswith("# ")), "?")
                log.error("betaflight CLI text:\n%s", text)
                raise SitlError(f"the SITL's CLI refused `{cmd[2:].strip()}`: {ln.strip()}")
        return text
