"""What the simulator and the sites need of a vehicle model and of a rotor mixer.

These are structural types (:class:`typing.Protocol`): a class conforms by having the
members, without inheriting. The type checker (``make lint``) holds every user of
"any model" or "any mixer" to them, and every model or mixer passed in to its side.

* :class:`RigidBodyModel`: ẋ = f(x, T, τ) with thrust T along the body up axis and
  body torque τ held over a step, as the quaternion model (2.60)–(2.62)
  (:class:`~common.models.quaternion_model.QuaternionModel`) and the Euler–Lagrange
  model (2.15)–(2.16) (:class:`~common.models.euler_lagrange.EulerLagrangeModel`) write it.
* :class:`RotorMixer`: the rotor model (2.1) and the mixing (2.59) between a wrench
  (T, τ) and the four rotor forces and speeds (:class:`~common.models.rotors.Mixer`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

from numpy.typing import ArrayLike

from common.maths.quaternion import Array


@runtime_checkable
class RigidBodyModel(Protocol):
    """A rigid-body vehicle model driven by thrust and body torque."""

    @property
    def mass_kg(self) -> float:
        """m, kg."""
        ...

    @property
    def g(self) -> float:
        """Gravity's magnitude, m/s²."""
        ...

    def derivative(self, x: ArrayLike, thrust_N: ArrayLike, torque_Nm: ArrayLike) -> Array:
        """ẋ = f(x, T, τ): thrust (...,), torque (..., 3); vectorised over leading axes."""
        ...


@runtime_checkable
class RotorMixer(Protocol):
    """Wrench (T, τ) ↔ rotor forces f_i (2.59) ↔ rotor speeds ω_i (2.1)."""

    def forces_for(self, thrust_N: ArrayLike, torque_Nm: ArrayLike) -> Array:
        """Rotor forces (..., 4) that produce the wrench, each within [0, f_max]."""
        ...

    def wrench_of(self, forces_N: ArrayLike) -> tuple[Array, Array]:
        """(T, τ) produced by rotor forces (2.59)."""
        ...

    def speeds_of(self, forces_N: ArrayLike) -> Array:
        """ω_i = sqrt(f_i / k_f) (2.1)."""
        ...

    def forces_of(self, speeds_rad_s: ArrayLike) -> Array:
        """f_i = k_f ω_i² (2.1)."""
        ...


if TYPE_CHECKING:  # the type checker proves the models and the mixer conform
    from common.models.euler_lagrange import EulerLagrangeModel
    from common.models.quaternion_model import QuaternionModel
    from common.models.rotors import Mixer

    _quaternion: type[RigidBodyModel] = QuaternionModel
    _euler_lagrange: type[RigidBodyModel] = EulerLagrangeModel
    _mixer: type[RotorMixer] = Mixer
