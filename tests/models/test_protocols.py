"""The model, mixer and law protocols are met by the classes the loops are given.

``make lint`` (mypy) proves the signatures; these checks see the members at run time,
so a renamed method fails here too.
"""

import numpy as np

from common.control.protocols import AttitudeLaw, FlightLaw, TranslationLaw
from common.control.quaternion_feedback import QuaternionController, QuaternionGains
from common.models.euler_lagrange import EulerLagrangeModel
from common.models.params import RotorParams
from common.models.protocols import RigidBodyModel, RotorMixer
from common.models.quaternion_model import QuaternionModel
from common.models.rotors import Mixer, MotorSet

J = np.diag([0.01, 0.01, 0.02])
ROTORS = RotorParams(arm_length_m=0.17, k_f=1e-5, k_tau=3e-7, f_max_N=4.0, motor_tau_s=0.02)


def test_quaternion_and_euler_lagrange_models_are_rigid_body_models() -> None:
    assert isinstance(QuaternionModel(1.0, J), RigidBodyModel)
    assert isinstance(EulerLagrangeModel(1.0, J), RigidBodyModel)


def test_the_mixer_of_the_motors_is_a_rotor_mixer() -> None:
    assert isinstance(MotorSet(ROTORS).mixer, RotorMixer)
    assert isinstance(Mixer(ROTORS), RotorMixer)


def test_the_quaternion_controller_is_a_flight_law() -> None:
    law = QuaternionController(1.0, J, QuaternionGains.diagonal(1.0, 2.0, 3.0, 4.0))
    for proto in (TranslationLaw, AttitudeLaw, FlightLaw):
        assert isinstance(law, proto)


def test_a_model_without_derivative_is_not_a_rigid_body_model() -> None:
    class NoDynamics:
        mass_kg = 1.0
        g = 9.81

    assert not isinstance(NoDynamics(), RigidBodyModel)
