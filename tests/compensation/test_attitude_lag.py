"""The attitude loop's lag in the ground predictor decides how far a delay-estimate error is
tolerated (issue 12): lockstep squares of the real master and slave (tests/compensation/
lockstep.py), ĥ 20 % too long at 400 ms of loop delay (3.1× the plain loop's edge)."""

from __future__ import annotations

from tests.compensation.lockstep import fly_square


def test_ftc_with_the_lag_as_delay_tolerates_a_20_percent_long_estimate_at_400_ms() -> None:
    """τ_A in the horizon (the default): the loop behind the predictor is the translational
    design, and ĥ × 1.2 at 400 ms still completes the square; the exact response model
    (that design with the attitude lag inside, phase margin ≈ 23°) diverges there."""
    lag = fly_square(200.0, "ftc", 1.2, duration_s=30.0)
    response = fly_square(200.0, "ftc", 1.2, duration_s=30.0,
                          extra=['control.ftc_attitude="response"'])
    assert lag["ftc_attitude"] == "delay" and response["ftc_attitude"] == "response"
    assert lag["loop_delay_ms"] == response["loop_delay_ms"] == 400.0
    assert not lag["diverged"] and lag["fallback_reports"] == 0
    assert lag["max_m"] < 0.8, lag
    assert response["diverged"] or response["rms_shifted_m"] > 2 * lag["rms_shifted_m"], \
        response
