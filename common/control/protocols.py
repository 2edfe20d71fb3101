"""What the loops need of a control law: the force, the attitude and the whole wrench.

Structural types (:class:`typing.Protocol`), checked by ``make lint`` at every user of
"any law" and at every law passed in. The quaternion controller
(:class:`~common.control.quaternion_feedback.QuaternionController`) is all three:

* :class:`TranslationLaw`: the desired force F_u of (2.85)–(2.86) / (3.13), which the
  ground loop of chapter 4 closes over the link (4.89)–(4.90);
* :class:`AttitudeLaw`: the desired attitude q_d (3.14) and the torque τ (2.87) / (3.15);
* :class:`FlightLaw`: both, and the wrench (T, τ) with thrust ‖F_u‖ (3.16) and the
  envelope's ``FLAG_*`` bits, on a 13-state (:mod:`common.models.state`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

from numpy.typing import ArrayLike

from common.control.bounded_force import Flags
from common.maths.quaternion import Array


@runtime_checkable
class TranslationLaw(Protocol):
    """F_u = −K_pt (ξ − ξ_ref) − K_dt (ξ̇ − ξ̇_ref) + m g e_up (2.85)–(2.86), (3.13)."""

    @property
    def mass_kg(self) -> float:
        """The m the law compensates gravity with, kg."""
        ...

    @property
    def g(self) -> float:
        """The g the law compensates gravity with, m/s²."""
        ...

    def force(self, xi: ArrayLike, xi_dot: ArrayLike, xi_ref: ArrayLike,
              xi_dot_ref: ArrayLike) -> Array:
        """Desired force F_u (..., 3) in the inertial frame."""
        ...


@runtime_checkable
class AttitudeLaw(Protocol):
    """q_d from F_u (3.14) and the body torque that tracks it (2.87), (3.15)."""

    def desired_attitude(self, F_u: ArrayLike, q_psi: ArrayLike = ...) -> Array:
        """q_d = q_t ⊗ q_ψ, q_t the shortest arc from the body up axis to F_u (3.14)."""
        ...

    def torque(self, q: ArrayLike, omega: ArrayLike, q_d: ArrayLike,
               omega_ref: ArrayLike = ...) -> Array:
        """Body torque τ (..., 3) (3.15)."""
        ...


@runtime_checkable
class FlightLaw(TranslationLaw, AttitudeLaw, Protocol):
    """The whole law on a 13-state: (T, τ, flags) of (3.13)–(3.16)."""

    def control(self, x: ArrayLike, xi_ref: ArrayLike, xi_dot_ref: ArrayLike,
                q_psi: ArrayLike = ...) -> tuple[Array, Array, Flags]:
        """Thrust ‖F_u‖ (3.16), torque (3.15) and the envelope's ``FLAG_*`` bits."""
        ...


if TYPE_CHECKING:  # the type checker proves the quaternion controller conforms
    from common.control.quaternion_feedback import QuaternionController

    _quaternion: type[FlightLaw] = QuaternionController
