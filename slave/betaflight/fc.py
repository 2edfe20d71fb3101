"""The flight controller as the slave's loop sees it: RC out, status and motors in.

:class:`FlightController` owns the namespace, the SITL and its MSP port. At start it
configures the firmware (:func:`slave.betaflight.config.cli_lines`), reads its version
(MSP_FC_VERSION, MSP_API_VERSION) and waits for the boot's arming-disable flags to
clear. In the loop nothing blocks: :meth:`send_rc` writes one MSP_SET_RAW_RC,
:meth:`poll` reads the replies and asks for MSP_STATUS_EX at ``status_rate_hz``,
:meth:`exchange` sends one ``fdm_packet`` and returns the newest motor values.

The ``fdm_packet`` timestamp advances 0.021 s per packet on purpose: the SITL sets its
clock rate from each pair of packets (``simRate`` = Δtimestamp / Δarrival, only when
Δtimestamp < 0.02 s), and on a loaded machine one late packet then made its clock race
past the 150 ms RX timeout (RXLOSS flickered, arming failed). With steps ≥ 0.02 s it keeps
``simRate`` = 1: the firmware runs on its own real-time clock, as on a board.
"""

from __future__ import annotations

import logging
import os
import struct
import time
from pathlib import Path
from typing import Any

from slave.betaflight import msp
from slave.betaflight.config import ARM_AUX_US, BetaflightConfig, cli_lines
from slave.betaflight.frames import SERVO_FORMAT
from slave.betaflight.netns import Namespace
from slave.betaflight.sitl import Sitl, SitlBindError, SitlError
from slave.betaflight.transport import MspPort

log = logging.getLogger(__name__)

FDM_TIMESTAMP_STEP_S = 0.021
START_ATTEMPTS = 4
REPO = Path(__file__).resolve().parents[2]


def _resolve(p: str) -> Path:
    path = Path(p)
    return path if path.is_absolute() else REPO / path


class FlightController:
    def __init__(self, cfg: BetaflightConfig, hover_throttle_us: int) -> None:
        self.cfg = cfg
        self.hover_throttle_us = hover_throttle_us
        self.ns: Namespace | None = None
        self.sitl: Sitl | None = None
        self.port: MspPort | None = None
        self.version = ""
        self.api_version = ""
        self.status: msp.StatusEx | None = None
        self.status_time_s = 0.0
        self._n_fdm = 0
        self._level = b""
        self._next_status = 0.0
        self.motors_out = (0.0, 0.0, 0.0, 0.0)
        self.motor_packets = 0
        self.rc_sent = 0
        self.rc_stopped = False
        self.run_dir: Path | None = None
        # what the summary reports about Betaflight's own failsafe and arming
        self.rxloss_seen_s: float | None = None
        self.failsafe_flags_seen: set[str] = set()
        self.armed_seen = False
        self.arm_refusals: list[dict[str, Any]] = []
        self.cycle_times_us: list[int] = []

    # -- start / stop ----------------------------------------------------------------
    def start(self, level_fdm: bytes) -> None:
        self._level = level_fdm
        self.ns = Namespace()
        stamp = time.strftime("%Y%m%dT%H%M%S")
        self.run_dir = _resolve(self.cfg.run_root) / f"{stamp}-{self.ns.name}"
        self.sitl = Sitl(_resolve(self.cfg.binary), self.run_dir, self.ns)
        try:
            self.sitl.start()
            time.sleep(0.2)
            self.sitl.open_udp()
            self.sitl.configure(cli_lines(self.cfg, self.hover_throttle_us), self._keep_alive)
            for attempt in range(1, START_ATTEMPTS + 1):
                time.sleep(0.2)
                self.sitl.open_udp()
                try:
                    self.port = self.sitl.connect_msp()
                    why = None if self._loop_running() else \
                        "the SITL's PID loop did not start (cycle time 0)"
                except SitlBindError as exc:
                    why = str(exc)
                if why is None:
                    break
                log.warning("betaflight: %s (attempt %d of %d): starting it again", why,
                            attempt, START_ATTEMPTS)
                self.sitl.close()
                if attempt == START_ATTEMPTS:
                    raise SitlError(f"the SITL did not come up in {START_ATTEMPTS} attempts "
                                    f"(the last: {why}); see {self.run_dir}/sitl.log")
                self.sitl.start()
            assert self.port is not None
            self.version = msp.parse_fc_version(
                self.port.ask(msp.MSP_FC_VERSION, keep_alive=self._keep_alive).payload)
            self.api_version = msp.parse_api_version(
                self.port.ask(msp.MSP_API_VERSION, keep_alive=self._keep_alive).payload)
            log.info("betaflight: firmware %s (MSP API %s) in %s", self.version,
                     self.api_version, self.ns.name)
            self._check_configured()
            self._wait_ready()
        except BaseException:
            self.close()
            raise

    def _check_configured(self) -> None:
        """The settings were kept: the ARM range on AUX1 is there (MSP_MODE_RANGES);
        else the firmware booted on its defaults and could never arm."""
        assert self.port is not None
        ranges = msp.mode_ranges(self.port.ask(msp.MSP_MODE_RANGES,
                                               keep_alive=self._keep_alive).payload)
        arm = (0, 0, msp.step_of_us(ARM_AUX_US[0]), msp.step_of_us(ARM_AUX_US[1]))
        if arm not in ranges:
            raise SitlError(f"Betaflight did not keep its configuration (no ARM range on "
                            f"AUX1 in MSP_MODE_RANGES {ranges}); see {self.run_dir}/sitl.log")

    def _loop_running(self, timeout_s: float = 2.0) -> bool:
        """Whether MSP_STATUS_EX reports a PID cycle time within ``timeout_s``: about
        one start in two on this machine the restarted SITL serves MSP but never runs its
        PID task (cycle time 0, BOOTGRACE forever); a fresh start cures it."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self._keep_alive()
            self.poll(time.monotonic())
            if self.status is not None and self.status.cycle_time_us > 0:
                return True
        return False

    def _keep_alive(self) -> None:
        self.exchange(self._level)
        time.sleep(0.0005)

    def _wait_ready(self) -> None:
        """Stream level packets and low-throttle RC until no arming flag but the boot's
        own is left (it needs RC and a still gyro)."""
        assert self.port is not None
        deadline = time.monotonic() + self.cfg.boot_timeout_s
        rc = idle_rc(armed=False)
        next_rc = 0.0
        while True:
            self._keep_alive()
            now = time.monotonic()
            if now >= next_rc:  # RC at 200 Hz, as in the loop's order of magnitude
                self.send_rc(rc)
                next_rc = now + 0.005
            self.poll(now)
            log.debug("betaflight: boot flags %s",
                      self.status.arming_disable_names if self.status else None)
            st = self.status
            if st is not None and st.arming_disable_flags == 0:
                return
            if time.monotonic() > deadline:
                names = st.arming_disable_names if st else ["no MSP_STATUS_EX reply"]
                raise SitlError(f"Betaflight still refuses to arm {self.cfg.boot_timeout_s:g} s "
                                f"after start: {', '.join(names)}")

    def close(self) -> None:
        if self.sitl is not None:
            self.sitl.close()
        self.port = None
        if self.ns is not None:
            self.ns.close()

    # -- the loop's exchanges ----------------------------------------------------------
    def exchange(self, fdm: bytes) -> tuple[float, float, float, float]:
        """Send one fdm_packet (timestamp overwritten, see module docstring); returns the
        newest motor values in packet order."""
        assert self.sitl is not None
        self._n_fdm += 1
        self.sitl.send_fdm(struct.pack("<d", self._n_fdm * FDM_TIMESTAMP_STEP_S) + fdm[8:])
        got = self.sitl.latest_motors()
        if got is not None and len(got) >= 16:
            self.motors_out = struct.unpack(SERVO_FORMAT, got[:16])
            self.motor_packets += 1
        return self.motors_out

    def send_rc(self, channels_us: list[int]) -> None:
        if self.rc_stopped or self.port is None:
            return
        self.port.write(msp.set_raw_rc(channels_us))
        self.rc_sent += 1

    def poll(self, now_s: float) -> None:
        assert self.port is not None
        if now_s >= self._next_status:
            self.port.request(msp.MSP_STATUS_EX)
            self._next_status = now_s + 1.0 / self.cfg.status_rate_hz
        for f in self.port.pump():
            if f.cmd == msp.MSP_STATUS_EX and not f.error:
                st = msp.parse_status_ex(f.payload)
                was_armed = self.status is not None and self.status.armed
                self.status = st
                self.status_time_s = now_s
                self.armed_seen |= st.armed
                self.cycle_times_us.append(st.cycle_time_us)
                names = st.arming_disable_names
                if "RXLOSS" in names or "FAILSAFE" in names:
                    if self.rxloss_seen_s is None and (st.armed or was_armed):
                        self.rxloss_seen_s = now_s  # Betaflight's RX-loss failsafe in flight
                        log.warning("betaflight: RX-loss failsafe (%s) while armed",
                                    ", ".join(names))
                    self.failsafe_flags_seen.update(n for n in names
                                                    if n in ("RXLOSS", "FAILSAFE"))

    def sitl_cpu_percent(self) -> float | None:
        """The SITL process's CPU time over its life so far, in % of one core (/proc)."""
        p = self.sitl.proc if self.sitl is not None else None
        if p is None:
            return None
        try:
            fields = Path(f"/proc/{p.pid}/stat").read_text().rsplit(")", 1)[1].split()
            ticks = os.sysconf("SC_CLK_TCK")
            cpu_s = (int(fields[11]) + int(fields[12])) / ticks
            with open("/proc/uptime") as fh:
                up_s = float(fh.read().split()[0])
            age_s = up_s - int(fields[19]) / ticks
        except (OSError, ValueError, IndexError):
            return None
        return round(100.0 * cpu_s / age_s, 1) if age_s > 0 else None

    def summary(self) -> dict[str, Any]:
        st = self.status
        ct = sorted(self.cycle_times_us)
        return {
            "firmware": f"Betaflight {self.version} (SITL)",
            "msp_api": self.api_version,
            "namespace": self.ns.name if self.ns else None,
            "run_dir": str(self.run_dir) if self.run_dir else None,
            "armed": st.armed if st else None,
            "armed_seen": self.armed_seen,
            "arming_disable_flags": st.arming_disable_names if st else None,
            "arm_refusals": self.arm_refusals,
            "cycle_time_us_p50": ct[len(ct) // 2] if ct else None,
            "cpu_load_percent": st.cpu_load_percent if st else None,
            "motor_outputs": [round(v, 4) for v in self.motors_out],
            "sitl_cpu_percent": self.sitl_cpu_percent(),
            "motor_packets": self.motor_packets,
            "rc_sent": self.rc_sent,
            "rx_failsafe": sorted(self.failsafe_flags_seen),  # any time, start-up included
            "rx_failsafe_in_flight": self.rxloss_seen_s is not None,  # once armed
        }


def idle_rc(armed: bool, throttle_us: int = 1000) -> list[int]:
    """Sticks centred, throttle at ``throttle_us``, AUX1 high when armed (AETR1234)."""
    return [1500, 1500, throttle_us, 1500, 2000 if armed else 1000, 1000, 1000, 1000]
