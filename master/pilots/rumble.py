"""Tactile cue: the joystick rumbles with the position error and on a link failsafe.

Thesis future work: tactile feedback, so the pilot *feels* how far the real drone is
behind the virtual one. Through pygame's ``Joystick.rumble(low, high, duration_ms)``
(SDL_JoystickRumble) where the device has rumble motors:

* **error cue** — with e = ξ_v − ξ_r,v (V frame) and the thresholds of ``[joystick]``,

      s(‖e‖) = 0                                           for ‖e‖ ≤ e_0,
      s(‖e‖) = s_min + (1 − s_min)·min(1, (‖e‖ − e_0)/(e_1 − e_0))   above,

  on the low-frequency (heavy) motor, with ``rumble_high_ratio``·s on the high one: it
  starts at s_min just beyond e_0 (``rumble_threshold_m``) and grows linearly to full
  strength at e_1 (``rumble_full_m``);
* **failsafe pattern** — distinct from any error level: pulses on the high-frequency
  motor only, 2 per second while the slave *holds* (``link_lost_hold``,
  ``master_restart``, or the master hears nothing), 4 per second on both motors while
  it *lands* (``link_lost_land``). It overrides the error cue.

Each request lasts ``rumble_refresh_s``·3, and is renewed every ``rumble_refresh_s`` (or
at once when the strength changes by more than 0.05), so the motors stop by themselves if
the master stalls. A joystick that cannot rumble (``rumble()`` returns False, or a
pygame without it) turns the cue off, and the log says so once.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from common.config import ConfigFile, Section, param, read_config
from common.maths.quaternion import Array

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RumbleConfig:
    """The ``rumble*`` keys of ``[joystick]``."""

    enabled: bool = param(True, key="rumble")
    threshold_m: float = param(0.15, key="rumble_threshold_m", ge=0)
    full_m: float = param(0.6, key="rumble_full_m", gt=0)
    min_strength: float = param(0.2, key="rumble_min_strength", ge=0, le=1)
    high_ratio: float = param(0.5, key="rumble_high_ratio", ge=0, le=1)
    refresh_s: float = param(0.1, key="rumble_refresh_s", gt=0, le=1)
    obstacle_m: float = param(1.0, key="rumble_obstacle_m", ge=0)

    @classmethod
    def from_section(cls, sec: Section) -> RumbleConfig:
        cfg = read_config(cls, sec)
        if cfg.full_m <= cfg.threshold_m:
            raise sec.fail("rumble_full_m", f"must be > rumble_threshold_m "
                                            f"({cfg.threshold_m:g}), got {cfg.full_m:g}")
        return cfg


@dataclass(frozen=True)
class Rumble:
    """One request: motor strengths in [0, 1] and how long it lasts."""

    low: float
    high: float
    duration_ms: int
    cause: str  # "error", "hold", "landing", "off"


def error_strength(e_norm_m: float | None, cfg: RumbleConfig) -> float:
    """s(‖e‖) of the module text: 0 up to the threshold, then s_min … 1 at ``full_m``."""
    if e_norm_m is None or not math.isfinite(e_norm_m) or e_norm_m <= cfg.threshold_m:
        return 0.0
    x = min(1.0, (e_norm_m - cfg.threshold_m) / (cfg.full_m - cfg.threshold_m))
    return cfg.min_strength + (1.0 - cfg.min_strength) * x


def failsafe_kind(failsafe: str, link_state: str) -> str | None:
    """"hold", "landing" or None for the slave's failsafe and the master's link state."""
    if "land" in failsafe:
        return "landing"
    if failsafe not in ("ok", "none", "") or link_state == "down":
        return "hold"
    return None


def failsafe_pulse(kind: str, t_s: float) -> tuple[float, float]:
    """(low, high) of the failsafe pattern at time ``t_s``: hold = 2 Hz pulses on the high
    motor (150 ms on), landing = 4 Hz pulses on both motors (120 ms on)."""
    if kind == "landing":
        on = (t_s % 0.25) < 0.12
        return (1.0, 1.0) if on else (0.0, 0.0)
    on = (t_s % 0.5) < 0.15
    return (0.0, 1.0) if on else (0.0, 0.0)


def obstacle_pulse(d_m: float | None, t_s: float, cfg: RumbleConfig) -> float:
    """The low motor's strength of the proximity pattern at ``t_s``: nothing beyond
    ``obstacle_m`` of the nearest known obstacle; nearer, pulses like a parking sensor,
    faster and stronger as the gap closes (2 Hz at obstacle_m, 8 Hz and full strength at
    contact; half of each period on)."""
    if d_m is None or cfg.obstacle_m <= 0 or d_m >= cfg.obstacle_m:
        return 0.0
    c = min(1.0, max(0.0, 1.0 - d_m / cfg.obstacle_m))  # closeness, 0 → 1
    rate_hz = 2.0 + 6.0 * c
    if (t_s * rate_hz) % 1.0 >= 0.5:
        return 0.0
    return cfg.min_strength + (1.0 - cfg.min_strength) * c


@runtime_checkable
class RumbleDevice(Protocol):
    """A joystick with rumble motors' interface (pygame's ``Joystick`` from 2.0.2 on)."""

    def rumble(self, low_frequency: float, high_frequency: float, duration: int) -> bool: ...

    def stop_rumble(self) -> None: ...


class TactileCue:
    """Drives one joystick's rumble from the session: :meth:`update` once per tick."""

    def __init__(self, cfg: RumbleConfig, device: RumbleDevice | None,
                 name: str = "joystick") -> None:
        self.cfg = cfg
        self.device = device
        self.name = name
        self.active = cfg.enabled and device is not None
        self.requests: list[Rumble] = []     # every request sent (bounded below)
        self._last: Rumble | None = None
        self._last_t = -math.inf

    def _unsupported(self, why: str) -> None:
        if self.active or self.device is not None:
            log.warning("tactile cue off: %s cannot rumble (%s)", self.name, why)
        self.active = False
        self.device = None

    def wanted(self, t_s: float, e_norm_m: float | None, failsafe: str = "ok",
               link_state: str = "up", obstacle_m: float | None = None) -> Rumble:
        """The request for this instant (pure apart from the config): the failsafe
        pattern, else the stronger of the error level and the obstacle pulse."""
        dur = round(3e3 * self.cfg.refresh_s)
        kind = failsafe_kind(failsafe, link_state)
        if kind is not None:
            lo, hi = failsafe_pulse(kind, t_s)
            return Rumble(lo, hi, dur, kind)
        s = error_strength(e_norm_m, self.cfg)
        near = obstacle_pulse(obstacle_m, t_s, self.cfg)
        if near > s:
            return Rumble(near, 0.0, dur, "obstacle")
        return Rumble(s, self.cfg.high_ratio * s, dur, "error" if s > 0 else "off")

    def update(self, t_s: float, e_norm_m: float | None, failsafe: str = "ok",
               link_state: str = "up", obstacle_m: float | None = None) -> Rumble | None:
        """Send the request when it changed or is due for renewal; returns what was sent."""
        if not self.active or self.device is None:
            return None
        r = self.wanted(t_s, e_norm_m, failsafe, link_state, obstacle_m)
        last = self._last
        if last is None and r.cause == "off":
            return None  # quiet from the start: nothing to stop
        changed = (last is None or abs(r.low - last.low) > 0.05
                   or abs(r.high - last.high) > 0.05 or r.cause != last.cause)
        due = t_s - self._last_t >= self.cfg.refresh_s and (r.low > 0 or r.high > 0)
        if not (changed or due):
            return None
        try:
            if r.low == 0.0 and r.high == 0.0:
                self.device.stop_rumble()
            elif not self.device.rumble(r.low, r.high, r.duration_ms):
                self._unsupported("SDL_JoystickRumble is not supported by the device")
                return None
        except Exception as exc:  # pygame.error or an unexpected driver failure
            self._unsupported(repr(exc))
            return None
        self._last, self._last_t = r, t_s
        if len(self.requests) < 100_000:
            self.requests.append(r)
        return r

    def on_tick(self, t_s: float, pilot: str, error: Array | None, failsafe: str,
                link_state: str, obstacle_m: float | None = None) -> None:
        """Once per master period: the session time, the pilot flying, the position
        error (None without a phantom), the slave's failsafe, the link state and the
        virtual drone's distance to the nearest obstacle it knows (None: none known)."""
        if pilot != "joystick":
            if self._last is not None and (self._last.low or self._last.high):
                self.update(t_s, None)
            return
        self.update(t_s, None if error is None else float(np.linalg.norm(error)),
                    failsafe, link_state, obstacle_m)

    def stop(self) -> None:
        if self.device is not None:
            try:
                self.device.stop_rumble()
            except Exception:  # at exit: never fatal
                log.debug("stop_rumble failed", exc_info=True)


def build_tactile_cue(cf: ConfigFile, joystick: object, name: str) -> TactileCue:
    """The cue of ``[joystick]`` for ``joystick`` (the session calls its :meth:`TactileCue.
    on_tick` every period); off when that joystick's type has no rumble interface."""
    cfg = RumbleConfig.from_section(cf.section("joystick", required=False))
    device = joystick if isinstance(joystick, RumbleDevice) else None
    if cfg.enabled and joystick is not None and device is None:
        log.warning("tactile cue off: %s cannot rumble (%s)", name,
                    "this pygame has no Joystick.rumble")
    cue = TactileCue(cfg, device if cfg.enabled else None, name)
    if cfg.enabled and cue.active:
        log.info("tactile cue on %s: rumble from ‖e‖ > %.2f m (full at %.2f m), "
                 "pulses on a link failsafe", name, cfg.threshold_m, cfg.full_m)
    return cue
