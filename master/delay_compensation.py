"""The master's side of delay compensation (design §9): control split, lead and errors.

:class:`Compensation` shapes what the session's reference carries (``[control]``,
``--control``, ``--predictor``, ``--lead``); the session builds the one reference of
the tick from it (:meth:`Compensation.shape`):

* **reference lead** (``lead = on``): the reference carries the virtual drone rolled
  forward over ĥ_up with its own model and the current sticks
  (:func:`common.control.reference_lead.roll_forward`);
* **ground control** (``mode = ground``): the reference also carries F_u of
  (4.89)–(4.90) computed on the latest state report, with or without the FTC
  predictor (4.91)–(4.92) (:class:`common.control.ground_loop.GroundLaw`), over the
  loop delay h = (age of the report here) + ĥ_up.

ĥ_up is measured, not configured: the median of the ``ref_age_ms`` the slave reports
(how old the reference it used was: the up-link delay including its playout buffer),
times ``delay_scale`` (for robustness sweeps).

It also measures the tracking error the way the delay chapter needs it, per state
report, with the report's send time t_r mapped to this clock:

* ``rms_m``: ‖ξ_r(t_r) − ξ_v(t_r)‖, real against virtual at the same instant;
* ``rms_shifted_m``: ‖ξ_r(t_r) − ξ_v(t_r − ĥ_up)‖, against the virtual drone delayed by
  the up-link delay (what an exact ground predictor achieves: the delay-free loop
  shifted by the up-link part).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.config import ConfigFile
from common.control.envelope import Envelope
from common.control.ground_loop import (
    ControlConfig,
    ControlMode,
    GroundLaw,
    delay_margin_s,
    lead_horizon_s,
)
from common.control.quaternion_feedback import QuaternionController, QuaternionGains
from common.control.reference_lead import continue_rollout, roll_forward
from common.control.virtual_pid import Sticks
from common.link import Received, StateReport
from common.maths.frames import vector_r_to_v, vector_v_to_r
from common.maths.quaternion import Array
from common.models.params import QuadParams
from common.models.state import POS, QUAT, VEL
from common.rounding import rounded
from common.stats import RunningRms
from master.virtual_drone import VirtualDrone

log = logging.getLogger(__name__)

#: Reports whose ref_age_ms make the ĥ_up median.
AGE_WINDOW = 100
#: Virtual-drone history kept for the shifted error (s).
HISTORY_S = 5.0
#: A rollout is carried on over at most this much (a master stalled longer starts afresh).
MAX_CARRY_S = 0.1
#: An error above this (m) counts a flight as diverged in the summary.
DIVERGED_M = 1.0


Vector = Sequence[float] | Array


@dataclass(frozen=True)
class Shaped:
    """What the reference of this tick carries: the virtual drone's state (or its lead)
    and the ground force F_u (R frame; None outside ground control)."""

    xi: Vector
    xi_dot: Vector
    q: Vector
    q_psi: Vector
    F_u: Array | None


class Compensation:
    """Lead, ground force and the two errors of one master session."""

    def __init__(self, cf: ConfigFile, control_dt_s: float) -> None:
        from master.build import build_drone

        self.cfg = ControlConfig.from_section(cf.section("control", required=False))
        p = QuadParams.from_section(cf.section("vehicle"))
        gains = QuaternionGains.from_section(cf.section("controller.slave"))
        self.gains = gains
        self.params = p
        law = QuaternionController(p.mass_kg, p.inertia_in("z"), gains, p.g, up="z")
        env = Envelope.from_section(p, cf.section("envelope", required=False))
        self.response: Array | None = None  # the attitude loop's unit step response
        self.attitude_lag_s: Array | None = None  # its equivalent delay τ_A per axis
        attitude = self.cfg.ftc_attitude if self.cfg.predictor == "ftc" else "off"
        ground = self.cfg.mode == ControlMode.GROUND
        if ground and attitude != "off":
            from common.sim.attitude_response import first_moment_s, force_step_response

            self.response = force_step_response(p, gains, env, control_dt_s)
            self.attitude_lag_s = first_moment_s(self.response, control_dt_s)
        self.ground = (GroundLaw(law, env, control_dt_s, self.cfg.predictor,
                                 response=self.response if attitude == "response" else None,
                                 lag_s=self.attitude_lag_s if attitude == "delay" else None)
                       if ground else None)
        self.shadow = build_drone(cf) if self.cfg.lead != "off" else None
        self.latest: Received | None = None
        self._ages: deque[float] = deque(maxlen=AGE_WINDOW)
        self._hist_t: deque[int] = deque()
        self._hist_x: deque[Array] = deque()
        self.same = RunningRms()
        self.shifted = RunningRms()
        self.loop_delays_s: deque[float] = deque(maxlen=6000)
        self.lead_s: deque[float] = deque(maxlen=6000)
        #: the last rollout: (started at, its sticks, ĥ_up then, last carried on at)
        self._rollout: tuple[int, Sticks, float, int] | None = None
        self.lead_steps = 0  # virtual-drone steps the lead took, fresh and carried on
        self.lead_fresh = 0  # fresh rollouts
        self.controls_seen: dict[str, int] = {}
        self.fallback_reports = 0

    # -- margins -----------------------------------------------------------------------
    def delay_margins_s(self) -> dict[str, float]:
        """Analytic delay margin h* of each axis of the linearised ground loop."""
        K_p, K_d = np.diag(self.gains.K_pt), np.diag(self.gains.K_dt)
        return {ax: delay_margin_s(self.params.mass_kg, float(K_p[i]), float(K_d[i]))[0]
                for i, ax in enumerate("xyz")}

    def response_phase_margin_rad(self) -> float:
        """Phase margin on x of the delay-free ground loop with the attitude response."""
        from common.sim.attitude_response import loop_with_response

        assert self.response is not None and self.ground is not None
        K_p, K_d = np.diag(self.gains.K_pt), np.diag(self.gains.K_dt)
        return loop_with_response(self.response[:, 0], self.ground.dt_s, self.params.mass_kg,
                                  float(K_p[0]), float(K_d[0]))[1]

    def describe(self) -> str:
        c = self.cfg
        m = self.delay_margins_s()
        lag = ""
        if self.attitude_lag_s is not None:
            m1 = self.attitude_lag_s
            how = ("as its equivalent delay τ_A" if c.ftc_attitude == "delay"
                   else "as its step response")
            pm = math.degrees(self.response_phase_margin_rad())
            lag = (f" (the attitude loop {how}: first moment {1e3 * m1[0]:.0f} ms"
                   f" on x, y, {1e3 * m1[2]:.0f} ms on z; with it inside, the delay-free"
                   f" loop's phase margin on x is {pm:.0f}°)")
        auto = (f" (from {c.lead_auto_ms / 2:g} ms of up-link age, all of it from "
                f"{c.lead_auto_ms:g} ms)" if c.lead == "auto" else "")
        return (f"control {c.mode}, predictor {c.predictor}{lag}, "
                f"lead {c.lead}{auto}"
                f"; analytic delay margin of the linearised ground loop m s² + (K_p + K_d s)"
                f" e^(-sh): h* = {m['x']:.3f} s (x, y), {m['z']:.3f} s (z)")

    # -- inputs ------------------------------------------------------------------------
    @property
    def h_up_s(self) -> float:
        """ĥ_up: the median up-link age the slave reports (0 before any)."""
        return float(np.median(self._ages)) / 1e3 if self._ages else 0.0

    def on_report(self, rx: Received, flight_on: bool) -> None:
        """One state report: ĥ_up, the slave's control and, while ``flight_on``, the two
        errors."""
        rep = rx.payload
        assert isinstance(rep, StateReport)
        self.latest = rx
        if rep.ref_age_ms is not None:
            self._ages.append(rep.ref_age_ms)
        self.controls_seen[rep.control] = self.controls_seen.get(rep.control, 0) + 1
        if rep.control == "fallback":
            self.fallback_reports += 1
        if flight_on and self._hist_t:
            t_r = rx.sent_ns
            real = vector_r_to_v(rep.xi_r)
            v_now = self._virtual_at(t_r)
            v_shift = self._virtual_at(t_r - int(self.h_up_s * 1e9))
            if v_now is not None and v_shift is not None:
                self.same.add(float(np.linalg.norm(real - v_now)))
                self.shifted.add(float(np.linalg.norm(real - v_shift)))

    def _virtual_at(self, t_ns: int) -> Array | None:
        ts = self._hist_t
        if not ts or t_ns < ts[0]:
            return None
        if t_ns >= ts[-1]:
            return self._hist_x[-1]
        i = int(np.searchsorted(np.asarray(ts), t_ns))
        t0, t1 = ts[i - 1], ts[i]
        a = (t_ns - t0) / (t1 - t0) if t1 > t0 else 0.0
        return (1 - a) * self._hist_x[i - 1] + a * self._hist_x[i]

    # -- output ------------------------------------------------------------------------
    def shape(self, drone: VirtualDrone, sticks: Sticks | None, now_ns: int) -> Shaped:
        """What the reference sent at ``now_ns`` carries: the virtual drone's state, led
        over ĥ_up with ``sticks`` (the pilot's, after any coupling), and/or F_u."""
        xi: Vector  # the reference as sent, or led by the shadow drone
        xi_dot: Vector
        q: Vector
        q_psi: Vector
        d = drone
        self._hist_t.append(now_ns)
        self._hist_x.append(d.position)
        while self._hist_t and now_ns - self._hist_t[0] > HISTORY_S * 1e9:
            self._hist_t.popleft()
            self._hist_x.popleft()
        # an up-link age beyond lead_max_s is not a delay to lead over but a fault (a
        # peer's clock estimate before it settles reported ~1000 s under the test clock,
        # and the rollout of 1000 s at 2 ms steps stalled the master's loop for 11 s):
        # no lead then
        h_up = self.h_up_s * self.cfg.delay_scale
        if h_up > self.cfg.lead_max_s:
            h_up = 0.0
        # auto leads the onboard loop only: in ground control the predictor compensates
        lead = "off" if self.cfg.lead == "auto" and self.ground is not None else self.cfg.lead
        h_up = lead_horizon_s(h_up, lead, self.cfg.lead_auto_ms / 1e3)
        xi, xi_dot = tuple(d.x[POS]), tuple(d.x[VEL])
        q, q_psi = tuple(d.x[QUAT]), tuple(d.yaw_quaternion)
        if self.shadow is not None and sticks is not None and d.armed and (
                h_up > 0.0 or self.cfg.lead == "on"):
            self._lead(d, sticks, h_up, now_ns)
            s = self.shadow
            xi, xi_dot, q, q_psi = s.x[POS], s.x[VEL], s.x[QUAT], s.yaw_quaternion
            self.lead_s.append(h_up)
        F_u = None
        if self.ground is not None and self.latest is not None:
            rep = self.latest.payload
            assert isinstance(rep, StateReport)
            age_s = max(0.0, (now_ns - self.latest.sent_ns) / 1e9)
            h = (age_s + self.h_up_s) * self.cfg.delay_scale
            self.loop_delays_s.append(age_s + self.h_up_s)
            F_u = self.ground.force(rep.xi_r, rep.xi_dot_r, vector_v_to_r(np.asarray(xi)),
                                    vector_v_to_r(np.asarray(xi_dot)), h)
        return Shaped(xi, xi_dot, q, q_psi, F_u)

    def _lead(self, d: VirtualDrone, sticks: Sticks, h_up: float, now_ns: int) -> None:
        """The shadow at ĥ_up ahead of ``d``: the last rollout carried on while the
        sticks hold (common.control.reference_lead), else a fresh one."""
        c, r = self.cfg, self._rollout
        assert self.shadow is not None
        if r is not None and now_ns - r[0] < c.lead_reanchor_s * 1e9 and self.shadow.armed \
                and _same_sticks(r[1], sticks, c.lead_stick_tol):
            advance = (now_ns - r[3]) / 1e9 + (h_up - r[2])
            if 0.0 <= advance <= MAX_CARRY_S:
                self.lead_steps += continue_rollout(self.shadow, r[1], advance, c.lead_dt_s)
                self._rollout = (r[0], r[1], h_up, now_ns)
                return
        self.lead_steps += roll_forward(self.shadow, d, sticks, h_up, c.lead_dt_s,
                                        c.lead_max_steps)
        self.lead_fresh += 1
        self._rollout = (now_ns, sticks, h_up, now_ns)

    # -- results -----------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        c = self.cfg
        loop = np.asarray(self.loop_delays_s) if self.loop_delays_s else None
        mx = self.same.max if self.same.n else None
        return {
            "control": {
                "mode": c.mode, "predictor": c.predictor, "lead": c.lead,
                "delay_scale": c.delay_scale,
                "ftc_attitude": c.ftc_attitude if self.attitude_lag_s is not None else "off",
                "attitude_lag_ms": None if self.attitude_lag_s is None
                else [rounded(1e3 * v, 1) for v in self.attitude_lag_s],
                "h_up_ms": rounded(1e3 * self.h_up_s),
                "loop_delay_ms_p50": rounded(1e3 * float(np.median(loop))) if loop is not None
                else None,
                "lead_steps": self.lead_steps, "lead_fresh_rollouts": self.lead_fresh,
                "lead_ms_p50": rounded(1e3 * float(np.median(self.lead_s))) if self.lead_s
                else None,
                "delay_margin_s": {k: rounded(v) for k, v in self.delay_margins_s().items()},
                "ground_limit_hits": self.ground.limit_hits if self.ground else None,
                "slave_control_seen": self.controls_seen,
                "fallback_reports": self.fallback_reports,
            },
            "rms_m": rounded(self.same.rms),
            "rms_shifted_m": rounded(self.shifted.rms),
            "max_m": rounded(mx),
            "max_shifted_m": rounded(self.shifted.max if self.shifted.n else None),
            "compensation_samples": self.same.n,
            "ground_fallback": self.fallback_reports > 0,
            "diverged": bool(self.fallback_reports > 0 or (mx is not None and mx > DIVERGED_M)),
        }


def _same_sticks(a: Sticks, b: Sticks, tol: float) -> bool:
    """Each axis within ``tol`` (an analog stick's noise is not a new command)."""
    return all(abs(x - y) <= tol for x, y in zip(a.as_tuple(), b.as_tuple(), strict=True))
