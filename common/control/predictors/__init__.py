"""Delay predictors of thesis chapter 4: Smith (4.22)–(4.23), FTC / Lemma 1 (4.24)–(4.32),
Euler–Lagrange set (4.76)–(4.87), quaternion (4.91)–(4.92), (4.98), (4.106)–(4.107)."""

from common.control.predictors.euler_lagrange import EulerLagrangePredictor
from common.control.predictors.ftc import ChainPredictor, chain_step, ftc_weights, taylor_transition
from common.control.predictors.quaternion import AttitudePredictor, TranslationPredictor
from common.control.predictors.smith import FirstOrderDeadTime, PIController, SmithPredictor

__all__ = [
    "AttitudePredictor",
    "ChainPredictor",
    "EulerLagrangePredictor",
    "FirstOrderDeadTime",
    "PIController",
    "SmithPredictor",
    "TranslationPredictor",
    "chain_step",
    "ftc_weights",
    "taylor_transition",
]
