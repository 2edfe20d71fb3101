"""Ground control of the translation over a delayed link (design §9, thesis 4.5 live).

The position loop runs at the ground station (the master), as in a motion-capture
arena: it takes the slave's *reported* state ξ_r, ξ̇_r (frame R, z up), the virtual drone
as the reference, and sends the force of (4.89)–(4.90)

    F_u = −K_pt (ξ̂ − ξ_ref) − K_dt (ξ̂̇ − ξ̇_ref) + m g e_z

which the slave applies at its playout time through its onboard attitude loop
(3.14)–(3.16). The loop delay is h = (age of the report at the master) + ĥ_up.

* ``predictor = "none"``: ξ̂ = the latest report (the plain delayed loop);
* ``predictor = "ftc"``: (4.91)–(4.92), ξ̂ = the latest report + the double integral of
  the forces sent during the last h (:class:`common.control.predictors.TranslationPredictor`,
  reused as it is: inputs by age, newest first, held for one link period each).
  (4.91)–(4.92) assume the vehicle produces F_u at once; the real one tilts first (its
  attitude loop (3.14)–(3.16): an S-shaped response with a first moment of ≈ 0.15 s on
  x and y, as long as most of the loop's delay margin). ``[control] ftc_attitude``
  chooses how the predictor accounts for it, from the vehicle's unit step response
  (:func:`common.sim.attitude_response.force_step_response`):

  - ``"delay"`` (the default, ``lag_s``): the response as its equivalent delay τ_A (its
    first moment, per axis). (4.91)–(4.92) predict over h + τ_A, the time at which the
    force sent now is produced, and the law aims at the reference τ_A ahead,
    ξ_ref + τ_A ξ̇_ref. The loop behind the predictor is then the translational design
    itself (phase margin ≈ 76°) instead of that design with the attitude lag inside
    (≈ 23°), so an error of the delay estimate is tolerated much further.
  - ``"response"`` (``response``): the integrals are of the force the vehicle *produces*,
    Σ_i (s_i − s_{i−1}) F_u(k − i): exact for the double integrator behind that response
    (the delay-free loop shifted by h, lag included), but that loop is poorly damped.
  - ``"off"``: (4.91)–(4.92) as written.

:func:`delay_margin_s` is the analytic delay margin of the linearised loop
m s² + (K_p + K_d s) e^{−sh}, the figure design §9 quotes (≈ 0.19 s for the default gains).
:func:`bound_force` keeps F_u inside the envelope's thrust and tilt (design §8) with
the slave's own bounded law (:func:`common.control.bounded_force.bounded_force`, vertical
priority, tilt limit, braking first), at the master (so the predictor integrates what the
slave will really apply) and at the slave.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike

from common.config import Section, param, read_config
from common.control.bounded_force import bounded_force
from common.control.envelope import Envelope
from common.control.predictors import TranslationPredictor
from common.control.protocols import TranslationLaw
from common.maths.quaternion import Array


class ControlMode(StrEnum):
    """Where the position loop runs (``[control] mode``, ``--control``; design §9)."""

    ONBOARD = "onboard"
    GROUND = "ground"


CONTROL_MODES = tuple(m.value for m in ControlMode)
PREDICTORS = ("none", "ftc")
FTC_ATTITUDE = ("delay", "response", "off")
LEAD_MODES = ("auto", "on", "off")


def lead_horizon_s(h_up_s: float, mode: str, auto_s: float) -> float:
    """How far ahead the reference is led (s): ĥ_up with the lead on, 0 with it off;
    ``auto``: 0 below ``auto_s``/2, all of ĥ_up from ``auto_s``, linear between, so the
    reference moves continuously as ĥ_up does (the thesis's unilateral scheme, without a
    lead, on a link of a few milliseconds; the lead where the delay costs the pilot)."""
    if mode == "on":
        return h_up_s
    if mode != "auto":
        return 0.0
    w = min(1.0, max(0.0, (h_up_s - 0.5 * auto_s) / (0.5 * auto_s)))
    return w * h_up_s


@dataclass(frozen=True)
class ControlConfig:
    """The ``[control]`` section (design §9): where the position loop runs and how the
    delay is compensated. Read by the master and the slave."""

    mode: str = param("onboard", choices=CONTROL_MODES)
    predictor: str = param("none", choices=PREDICTORS, doc="ground: (4.91)-(4.92)")
    lead: str = param("auto", choices=LEAD_MODES,
                      doc="roll the virtual drone forward over ĥ_up: on, off, or auto (on "
                          "above lead_auto_ms of ĥ_up, ramped in from half of it)")
    lead_auto_ms: float = param(30.0, gt=0, le=1000,
                                doc="lead auto: ĥ_up from which the whole of it is led "
                                    "(none below half of it, linear between)")
    delay_scale: float = param(1.0, gt=0, le=5, doc="ĥ = scale × measured (0.8 … 1.2)")
    lead_dt_s: float = param(0.002, gt=0, le=0.05, doc="step of the reference-lead rollout")
    lead_max_s: float = param(1.0, gt=0, le=5.0,
                              doc="an up-link age beyond this is a fault, not a delay: no "
                                  "lead then (the link's failsafe holds sooner)")
    lead_max_steps: int = param(125, ge=1, le=10_000,
                                doc="steps of one lead rollout at most: a longer ĥ_up takes "
                                    "longer steps (a bounded cost per reference)")
    lead_reanchor_s: float = param(0.2, ge=0, le=10,
                                   doc="while the sticks hold, the last rollout is carried "
                                       "on; a fresh one from the virtual drone at least "
                                       "this often (0: every reference)")
    lead_stick_tol: float = param(0.01, ge=0, le=0.5,
                                  doc="sticks that moved less than this (each axis) have "
                                      "not changed, for carrying the rollout on")
    ground_silence_s: float = param(0.3, gt=0, le=5,
                                    doc="slave: no fresh F_u this long -> onboard hold")
    ground_limit_hold_s: float = param(0.5, gt=0, le=60,
                                       doc="slave: F_u at the envelope limit this long -> hold")
    ground_max_error_m: float = param(1.5, gt=0,
                                      doc="slave: this far from ξ_ref in ground -> hold")
    ftc_attitude: str = param("delay", choices=FTC_ATTITUDE,
                              doc="ftc and the attitude loop's lag: as its equivalent delay "
                                  "τ_A (delay), its step response (response), or ignored "
                                  "(off)")

    @classmethod
    def from_section(cls, sec: Section) -> ControlConfig:
        return read_config(cls, sec)


def delay_margin_s(mass_kg: float, K_p: float, K_d: float) -> tuple[float, float, float]:
    """(h*, ω_c, phase margin) of L(s) = (K_p + K_d s) e^{−sh} / (m s²).

    Crossover |K_p + j K_d ω| = m ω²: ω_c² = (K_d² + sqrt(K_d⁴ + 4 m² K_p²)) / (2 m²);
    phase margin φ = atan(K_d ω_c / K_p) (the double integrator's −180° is offset by
    the PD's lead); delay margin h* = φ / ω_c. K_p = 5, K_d = 2.9, m = 0.42:
    ω_c ≈ 7.1 rad/s, φ ≈ 76°, h* ≈ 0.19 s (design §9).
    """
    w2 = (K_d ** 2 + math.sqrt(K_d ** 4 + 4.0 * mass_kg ** 2 * K_p ** 2)) / (2 * mass_kg ** 2)
    w_c = math.sqrt(w2)
    phi = math.atan2(K_d * w_c, K_p)
    return phi / w_c, w_c, phi


def bound_force(F_u: ArrayLike, env: Envelope,
                velocity: ArrayLike | None = None) -> tuple[Array, bool]:
    """F_u inside the envelope (R frame, z up); (bounded force, whether a limit bit).

    The slave's bounded law (design §8, :func:`common.control.bounded_force.bounded_force`):
    F_z in [THRUST_FLOOR_FRACTION m g, T_usable cos θ_max] first, then the horizontal
    part to min(sqrt(T_usable² − F_z²), F_z tan θ_max), braking part first when the
    velocity is given. Unchanged (the same floats) while no limit bites.
    """
    F, flags = bounded_force(np.asarray(F_u, dtype=float), env, velocity=velocity)
    return F, bool(flags != 0)


def response_taps(response: ArrayLike) -> Array:
    """The taps s_k − s_{k−1} (s_{−1} = 0) of a unit step response s_k, along axis 0.

    The response is scaled to end at 1 first, so a held F_u is produced exactly: the
    force produced at step k is Σ_i taps_i F_u(k − i).
    """
    s = np.asarray(response, dtype=float)
    return np.diff(s / s[-1], axis=0, prepend=0.0)


@dataclass(frozen=True)
class ForceModeReference:
    """The position reference under which the slave law (3.13) gives exactly F_u.

        ξ_ref = ξ + K_pt⁻¹ (F_u − m g e_z),   ξ̇_ref = ξ̇
        ⇒ −K_pt (ξ − ξ_ref) − K_dt (ξ̇ − ξ̇_ref) + m g e_z = F_u

    How a vehicle whose controller takes position references applies a ground command
    (design §9): recomputed every control period from the current state. One formula for
    the slave (:mod:`slave.force_mode`), the predictive display's rollout
    (:mod:`master.prediction`) and the attitude-response measurement
    (:mod:`common.sim.attitude_response`).
    """

    K_pt_inv: Array
    weight: Array  # m g e_z (R frame, z up)

    @classmethod
    def of(cls, K_pt: ArrayLike, weight_N: float) -> ForceModeReference:
        return cls(np.linalg.inv(np.asarray(K_pt, float)), np.array([0.0, 0.0, weight_N]))

    def __call__(self, xi: Array, xi_dot: Array, F_u: ArrayLike) -> tuple[Array, Array]:
        """(ξ_ref, ξ̇_ref) for the state (ξ, ξ̇) and the force F_u (R frame)."""
        return xi + self.K_pt_inv @ (np.asarray(F_u, float) - self.weight), xi_dot.copy()


class GroundLaw:
    """(4.89)–(4.90) on the reported state, with or without the FTC predictor (4.91)–(4.92).

    ``force(xi, xi_dot, xi_ref, xi_dot_ref, h_s)`` returns the bounded F_u to send now and
    remembers it as the newest input of the delay line. ``h_s`` is the loop delay: the
    age of the report plus ĥ_up; the predictor integrates the ``round(h/dt)`` newest
    forces sent before this one (those act between the report and the moment this one
    arrives). ``response`` (L, 3), the vehicle's unit step response per period of
    ``dt_s``, makes the predictor integrate the produced force instead of F_u itself.
    ``lag_s`` (3,), the attitude loop's equivalent delay τ_A per axis, makes it predict
    over h + τ_A and aim at ξ_ref + τ_A ξ̇_ref (at most one of the two).
    """

    def __init__(self, law: TranslationLaw, env: Envelope, dt_s: float,
                 predictor: str = "none", history_s: float = 2.0,
                 response: ArrayLike | None = None, lag_s: ArrayLike | None = None) -> None:
        if predictor not in PREDICTORS:
            raise ValueError(f"predictor must be one of {PREDICTORS}, got {predictor!r}")
        if response is not None and lag_s is not None:
            raise ValueError("give the attitude loop as response or as lag_s, not both")
        self.lag_s: Array | None = None
        if lag_s is not None:
            lag = np.asarray(lag_s, dtype=float)
            if lag.shape != (3,) or not np.all((lag >= 0) & (lag < history_s)):
                raise ValueError(f"lag_s must be 3 delays in [0, {history_s}) s, got {lag_s!r}")
            self.lag_s = lag
        self.law = law
        self.env = env
        self.dt_s = dt_s
        self.predictor = predictor
        self.ages = max(1, round(history_s / dt_s))
        self._sent = np.zeros((self.ages, 1, 3))  # by age, newest first
        self._sent[:, 0, 2] = law.mass_kg * law.g
        self.taps: Array | None = None
        self._applied: Array | None = None  # with taps: the force produced, by age
        if response is not None:
            s_k = np.asarray(response, dtype=float)
            if s_k.ndim != 2 or s_k.shape[1] != 3 or not 0 < len(s_k) <= self.ages:
                raise ValueError(f"response must be (L, 3) with 0 < L <= {self.ages}, "
                                 f"got shape {s_k.shape}")
            self.taps = response_taps(s_k)
            self._applied = self._sent.copy()
        self._pred: dict[int, TranslationPredictor] = {}
        self.limit_hits = 0

    def _predictor(self, n: int) -> TranslationPredictor:
        p = self._pred.get(n)
        if p is None:
            p = TranslationPredictor(self.dt_s, n * self.dt_s, self.law.mass_kg, self.law.g,
                                     up_index=2, ages=n)
            self._pred[n] = p
        return p

    def predict(self, xi: ArrayLike, xi_dot: ArrayLike, h_s: float) -> tuple[Array, Array]:
        """(ξ̂, ξ̂̇): the report itself (``none``) or (4.91)–(4.92) over h (``ftc``)."""
        xi, xi_dot = np.asarray(xi, float), np.asarray(xi_dot, float)
        if self.predictor == "none":
            return xi, xi_dot
        produced = self._sent if self._applied is None else self._applied
        if self.lag_s is None:
            a, b = self._predictor(self._steps(h_s)).predict(xi[None], xi_dot[None], produced)
            return a[0], b[0]
        xi_hat, xi_dot_hat = np.empty(3), np.empty(3)
        steps = [self._steps(h_s + tau) for tau in self.lag_s]
        for n in set(steps):  # one prediction per distinct horizon (x, y share theirs)
            a, b = self._predictor(n).predict(xi[None], xi_dot[None], produced)
            axes = [i for i, k in enumerate(steps) if k == n]
            xi_hat[axes], xi_dot_hat[axes] = a[0, axes], b[0, axes]
        return xi_hat, xi_dot_hat

    def _steps(self, h_s: float) -> int:
        return min(self.ages, max(1, round(h_s / self.dt_s)))

    def force(self, xi: ArrayLike, xi_dot: ArrayLike, xi_ref: ArrayLike,
              xi_dot_ref: ArrayLike, h_s: float) -> Array:
        xi_hat, xi_dot_hat = self.predict(xi, xi_dot, h_s)
        if self.lag_s is not None and self.predictor == "ftc":
            # the force sent now is produced τ_A after it arrives: aim τ_A ahead too
            xi_ref = np.asarray(xi_ref, float) + self.lag_s * np.asarray(xi_dot_ref, float)
        F = self.law.force(xi_hat, xi_dot_hat, xi_ref, xi_dot_ref)
        F, hit = bound_force(F, self.env, xi_dot_hat)
        self.limit_hits += int(hit)
        self._sent = np.roll(self._sent, 1, axis=0)
        self._sent[0, 0] = F
        if self.taps is not None and self._applied is not None:
            self._applied = np.roll(self._applied, 1, axis=0)
            L = len(self.taps)
            self._applied[0, 0] = np.einsum("ld,ld->d", self.taps, self._sent[:L, 0])
        return F
