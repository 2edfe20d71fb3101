"""Rotor model (2.1)–(2.4) and mixing (2.59), with per-motor saturation and lag.

    f_i = k_f ω_i²,   τ_i = k_τ ω_i²
    T = Σ f_i,  τ = ( l(f1 + f4 − f2 − f3),  l(f1 + f2 − f3 − f4),  Σ (−1)^{i+1} τ_i )

The emulated drone inverts this mixing, clips each motor to [0, f_max] and lets each
rotor speed follow its command with a first-order lag (exact discretisation).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from common.maths.quaternion import Array
from common.models.params import RotorParams


def mixing_matrix(p: RotorParams) -> Array:
    """M with (T, τx, τy, τz) = M f for rotor forces f (2.59); c = k_τ / k_f."""
    ell = p.arm_length_m
    c = p.k_tau / p.k_f
    return np.array(
        [
            [1.0, 1.0, 1.0, 1.0],
            [ell, -ell, -ell, ell],
            [ell, ell, -ell, -ell],
            [c, -c, c, -c],
        ]
    )


@dataclass(frozen=True)
class Mixer:
    """Maps a wrench (T, τ) to per-motor forces and back, with saturation."""

    rotors: RotorParams
    M: Array = field(init=False, repr=False)
    M_inv: Array = field(init=False, repr=False)

    def __post_init__(self) -> None:
        M = mixing_matrix(self.rotors)
        object.__setattr__(self, "M", M)
        object.__setattr__(self, "M_inv", np.linalg.inv(M))

    def forces_for(self, thrust_N: ArrayLike, torque_Nm: ArrayLike) -> Array:
        """Motor forces for a desired wrench, each within [0, f_max] (per-motor saturation).

        When f = M⁻¹ (T, τ) lies in [0, f_max]⁴ it is returned as is (the exact
        inversion). When it would leave the box, the wrench is given up in order of
        importance for staying upright, as flight stacks do: the roll/pitch torque is
        kept (scaled down only if its spread alone exceeds f_max), the collective thrust
        is shifted into the range the roll/pitch torque leaves, then the yaw torque is
        scaled to what is left. A plain clip of each f_i would let a large yaw demand
        (yaw authority is k_τ/k_f ≈ 3 % of the roll/pitch one) or a thrust at the limit
        destroy the tilt correction. Vectorised over leading axes.
        """
        f_max = self.rotors.f_max_N
        T = np.asarray(thrust_N, dtype=np.float64)
        tau = np.asarray(torque_Nm, dtype=np.float64)
        Mi = self.M_inv
        f_T = T[..., None] * Mi[:, 0]
        f_rp = tau[..., 0:1] * Mi[:, 1] + tau[..., 1:2] * Mi[:, 2]
        f_y = tau[..., 2:3] * Mi[:, 3]
        exact = f_T + f_rp + f_y
        tol = _INSIDE_TOL * f_max  # round-off of M⁻¹ M f at the faces of the box
        inside = np.all((exact >= -tol) & (exact <= f_max + tol), axis=-1, keepdims=True)
        # Outside the box: roll/pitch first, then collective thrust, then yaw.
        spread = f_rp.max(axis=-1) - f_rp.min(axis=-1)
        s_rp = np.where(spread > f_max, f_max / np.where(spread > 0, spread, 1.0), 1.0)
        f_rp = s_rp[..., None] * f_rp
        per_motor = np.clip(0.25 * T, -f_rp.min(axis=-1), f_max - f_rp.max(axis=-1))
        f = per_motor[..., None] + f_rp
        s_y = _largest_fraction(f, f_y, f_max)
        f = f + s_y[..., None] * f_y
        return np.clip(np.where(inside, exact, f), 0.0, f_max)

    def wrench_of(self, forces_N: ArrayLike) -> tuple[Array, Array]:
        """(T, τ) produced by motor forces (2.59)."""
        w = np.asarray(forces_N, float) @ self.M.T
        return w[..., 0], w[..., 1:4]

    def speeds_of(self, forces_N: ArrayLike) -> Array:
        """Rotor speeds ω_i = sqrt(f_i / k_f) (2.1)."""
        return np.sqrt(np.maximum(np.asarray(forces_N, float), 0.0) / self.rotors.k_f)

    def forces_of(self, speeds_rad_s: ArrayLike) -> Array:
        """f_i = k_f ω_i² (2.1)."""
        w = np.asarray(speeds_rad_s, float)
        return self.rotors.k_f * w * w


_INSIDE_TOL = 1e-12


def _largest_fraction(a: Array, b: Array, f_max: float) -> Array:
    """Largest s ∈ [0, 1] with 0 ≤ a + s b ≤ f_max for every motor (last axis)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        up = np.where(b > 0, (f_max - a) / b, np.inf)
        down = np.where(b < 0, -a / b, np.inf)
    s = np.minimum(up, down).min(axis=-1)
    return np.clip(s, 0.0, 1.0)


class MotorSet:
    """Four motors: commanded speeds → actual speeds through a first-order lag.

    ω̇_i = (ω_cmd,i − ω_i)/τ_m, integrated exactly over a step with the command held:
    ω ← ω_cmd + (ω − ω_cmd) e^{−dt/τ_m}. τ_m = 0 makes the motors ideal.
    """

    def __init__(self, rotors: RotorParams, initial_speed_rad_s: ArrayLike = 0.0) -> None:
        self.mixer = Mixer(rotors)
        self.tau_s = rotors.motor_tau_s
        self.speeds_rad_s: Array = np.broadcast_to(
            np.asarray(initial_speed_rad_s, float), (4,)
        ).copy()
        self.command_rad_s: Array = self.speeds_rad_s.copy()

    def set_hover(self, mass_kg: float, g: float) -> None:
        self.speeds_rad_s[:] = np.sqrt(mass_kg * g / 4.0 / self.mixer.rotors.k_f)
        self.command_rad_s[:] = self.speeds_rad_s

    def stop(self) -> None:
        self.speeds_rad_s[:] = 0.0
        self.command_rad_s[:] = 0.0

    def command(self, thrust_N: float, torque_Nm: ArrayLike) -> Array:
        """Set the speed commands from a desired wrench (saturated); returns the commands."""
        self.command_rad_s = self.mixer.speeds_of(self.mixer.forces_for(thrust_N, torque_Nm))
        return self.command_rad_s

    def advance(self, dt_s: float) -> tuple[float, Array]:
        """Move the actual speeds toward the commands over dt; returns the wrench
        (T, τ) the rotors produce at the end of the step (held over the next step)."""
        if self.tau_s > 0.0:
            a = np.exp(-dt_s / self.tau_s)
            self.speeds_rad_s = self.command_rad_s + (self.speeds_rad_s - self.command_rad_s) * a
        else:
            self.speeds_rad_s = self.command_rad_s.copy()
        T, tau = self.mixer.wrench_of(self.mixer.forces_of(self.speeds_rad_s))
        return float(T), tau
