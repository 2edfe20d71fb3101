"""Pure parts of the live delay compensation: margin, bound, force mode, predictor, lead."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.config import ConfigFile
from common.control.envelope import Envelope
from common.control.ground_loop import ControlConfig, GroundLaw, bound_force, delay_margin_s
from common.control.quaternion_feedback import QuaternionController, QuaternionGains
from common.control.reference_lead import roll_forward
from common.control.virtual_pid import Sticks
from common.models.params import QuadParams
from master.build import build_drone
from slave.force_mode import ForceCommand, GroundForce
from tests.support.processes import CONFIG

CF = ConfigFile.load(CONFIG)
P = QuadParams.from_section(CF.section("vehicle"))
G = QuaternionGains.from_section(CF.section("controller.slave"))
ENV = Envelope.from_section(P, CF.section("envelope", required=False))
LAW = QuaternionController(P.mass_kg, P.inertia_in("z"), G, P.g, up="z")


def test_delay_margin_of_the_linearised_loop_is_spec_8_2() -> None:
    h, w_c, phi = delay_margin_s(0.42, 5.0, 2.9)
    assert w_c == pytest.approx(7.1, abs=0.05)
    assert math.degrees(phi) == pytest.approx(76.0, abs=0.6)
    assert h == pytest.approx(0.19, abs=0.005)


def test_bound_force_keeps_tilt_and_thrust_and_passes_small_forces() -> None:
    hover = np.array([0.1, -0.2, P.mass_kg * P.g])
    F, hit = bound_force(hover, ENV)
    assert not hit and np.array_equal(F, hover)
    F, hit = bound_force([30.0, 0.0, 1.0], ENV)
    assert hit
    assert math.atan2(math.hypot(F[0], F[1]), F[2]) <= ENV.tilt_max_rad + 1e-9
    assert np.linalg.norm(F) <= ENV.thrust_usable_N + 1e-9


def test_force_mode_reference_makes_the_slave_law_give_F_u() -> None:
    g = GroundForce(ControlConfig(mode="ground"), ENV, G.K_pt)
    x = np.zeros(13)
    x[0:3], x[3:6], x[6] = (0.3, -1.0, 1.2), (0.5, 0.1, -0.2), 1.0
    F_u = np.array([0.4, -0.3, 4.3])
    g.offer(ForceCommand(F_u, np.array([1.0, 0, 0, 0]), x[0:3].copy(), 1), 0.0)
    ref = g.reference(x, 0.01)
    assert ref is not None and g.control == "ground"
    F = LAW.force(x[0:3], x[3:6], ref.xi, ref.xi_dot)
    np.testing.assert_allclose(F, F_u, atol=1e-12)


@pytest.mark.parametrize("reason", ["silence", "error", "limit"])
def test_force_mode_falls_back_to_a_hold(reason: str) -> None:
    cfg = ControlConfig(mode="ground", ground_silence_s=0.1, ground_limit_hold_s=0.3,
                        ground_max_error_m=1.0)
    g = GroundForce(cfg, ENV, G.K_pt)
    x = np.zeros(13)
    x[2], x[6] = 1.0, 1.0
    F = np.array([0.0, 0.0, 4.0]) if reason != "limit" else np.array([20.0, 0.0, 4.0])
    xi_ref = x[0:3] + (np.array([2.0, 0, 0]) if reason == "error" else 0.0)
    q = np.array([1.0, 0, 0, 0])
    g.offer(ForceCommand(F, q, xi_ref, 1), 0.0)
    t = 0.0
    for k in range(100):
        t = 0.01 * k
        if reason == "limit":
            g.offer(ForceCommand(F, q, xi_ref, k + 2), t)
        ref = g.reference(x, t)
    assert g.fallback == reason and g.control == "fallback"
    assert ref is not None and np.allclose(ref.xi, x[0:3]) and np.allclose(ref.xi_dot, 0)


def test_ftc_prediction_is_exact_for_the_double_integrator() -> None:
    """With the plant = m ξ̈ = F − m g e_z and the forces it was sent, (4.91)–(4.92)
    predicts the state h later exactly (the chapter-4 predictor, reused)."""
    dt, n = 0.01, 30
    gl = GroundLaw(LAW, ENV, dt, "ftc")
    rng = np.random.default_rng(1)
    xi, v = np.array([0.0, 0.0, 1.0]), np.zeros(3)
    for _ in range(n):  # send n forces (kept inside the envelope)
        gl.force(xi, v, xi + rng.normal(0, 0.05, 3), np.zeros(3), n * dt)
    xi_hat, v_hat = gl.predict(xi, v, n * dt)
    x, vv = xi.copy(), v.copy()
    for a in range(n - 1, -1, -1):  # oldest first, held dt each
        acc = gl._sent[a, 0] / P.mass_kg - np.array([0, 0, P.g])
        x, vv = x + vv * dt + 0.5 * acc * dt * dt, vv + acc * dt
    np.testing.assert_allclose(xi_hat, x, atol=1e-12)
    np.testing.assert_allclose(v_hat, vv, atol=1e-12)


def test_reference_lead_matches_the_virtual_drone_ahead_with_held_sticks() -> None:
    d, shadow = build_drone(CF), build_drone(CF)
    d.armed = True
    s = Sticks(roll=0.2, pitch=-0.3, yaw=0.1, thrust=0.3)
    for _ in range(500):
        d.step(s, 0.001)
    roll_forward(shadow, d, s, 0.2, 0.001)
    for _ in range(200):
        d.step(s, 0.001)
    np.testing.assert_allclose(shadow.x[0:6], d.x[0:6], atol=1e-9)
    roll_forward(shadow, d, s, 0.0, 0.001)
    assert shadow.x == d.x


def test_ftc_with_the_attitude_response_predicts_the_force_the_vehicle_produces() -> None:
    """With ``response``, (4.91)–(4.92) integrate Σ_i (s_i − s_{i−1}) F_u(k − i): exact for
    a double integrator driven through that response, and a held F_u is produced exactly."""
    dt, n, L = 0.01, 40, 25
    s = 1.0 - np.exp(-np.arange(1, L + 1) * dt / 0.05)[:, None] * np.ones(3)
    gl = GroundLaw(LAW, ENV, dt, "ftc", response=s)
    rng = np.random.default_rng(2)
    xi, v = np.array([0.0, 0.0, 1.0]), np.zeros(3)
    for _ in range(n):
        gl.force(xi, v, xi + rng.normal(0, 0.05, 3), np.zeros(3), n * dt)
    taps = np.diff(np.concatenate([np.zeros((1, 3)), s / s[-1]]), axis=0)
    sent = gl._sent[:, 0]  # newest first
    produced = np.array([np.einsum("ld,ld->d", taps, sent[a:a + L]) for a in range(n)])
    xi_hat, v_hat = gl.predict(xi, v, n * dt)
    x, vv = xi.copy(), v.copy()
    for a in range(n - 1, -1, -1):
        acc = produced[a] / P.mass_kg - np.array([0, 0, P.g])
        x, vv = x + vv * dt + 0.5 * acc * dt * dt, vv + acc * dt
    np.testing.assert_allclose(xi_hat, x, atol=1e-12)
    np.testing.assert_allclose(v_hat, vv, atol=1e-12)
    assert not np.allclose(produced[0], sent[0])  # the lag is really there
    held = GroundLaw(LAW, ENV, dt, "none", response=s)  # constant F_u: a held command
    for _ in range(L + 1):
        F = held.force(xi, v, xi + np.array([0.05, 0.0, 0.0]), np.zeros(3), dt)
    np.testing.assert_allclose(held._applied[0, 0], F, atol=1e-12)


def test_ftc_with_the_attitude_lag_as_delay_predicts_over_h_plus_tau_per_axis() -> None:
    """``lag_s``: (4.91)–(4.92) over h + τ_A on each axis (x, y one horizon, z its own):
    exact for a double integrator whose input acts h + τ_A after it is sent."""
    dt, n = 0.01, 30
    lag = np.array([0.15, 0.15, 0.02])
    gl = GroundLaw(LAW, ENV, dt, "ftc", lag_s=lag)
    rng = np.random.default_rng(3)
    xi, v = np.array([0.0, 0.0, 1.0]), np.zeros(3)
    for _ in range(n + 20):
        gl.force(xi, v, xi + rng.normal(0, 0.05, 3), np.zeros(3), n * dt)
    xi_hat, v_hat = gl.predict(xi, v, n * dt)
    for axis, tau in enumerate(lag):
        m = n + round(tau / dt)  # forces pending over h + τ_A on this axis
        x, vv = xi.copy(), v.copy()
        for a in range(m - 1, -1, -1):
            acc = gl._sent[a, 0] / P.mass_kg - np.array([0, 0, P.g])
            x, vv = x + vv * dt + 0.5 * acc * dt * dt, vv + acc * dt
        assert xi_hat[axis] == pytest.approx(x[axis], abs=1e-12)
        assert v_hat[axis] == pytest.approx(vv[axis], abs=1e-12)
    assert abs(xi_hat[0] - GroundLaw(LAW, ENV, dt, "ftc").predict(xi, v, n * dt)[0][0]) > 0


def test_ftc_with_the_attitude_lag_aims_at_the_reference_tau_ahead() -> None:
    lag = np.array([0.15, 0.15, 0.02])
    xi, v = np.array([0.1, -0.2, 1.0]), np.array([0.3, 0.0, 0.1])
    r, r_dot = np.array([0.5, 0.5, 1.2]), np.array([0.4, -0.2, 0.1])
    led = GroundLaw(LAW, ENV, 0.01, "ftc", lag_s=lag)
    xi_hat, v_hat = led.predict(xi, v, 0.2)
    F = led.force(xi, v, r, r_dot, 0.2)
    expect, _ = bound_force(LAW.force(xi_hat, v_hat, r + lag * r_dot, r_dot), ENV, v_hat)
    np.testing.assert_allclose(F, expect, atol=1e-12)
    plain = GroundLaw(LAW, ENV, 0.01, "none", lag_s=lag)  # the plain loop: no lead, no lag
    np.testing.assert_allclose(plain.force(xi, v, r, r_dot, 0.2),
                               bound_force(LAW.force(xi, v, r, r_dot), ENV, v)[0], atol=1e-12)


@pytest.mark.parametrize("kw, match", [
    ({"lag_s": [0.1, 0.1]}, "lag_s must be 3 delays"),
    ({"lag_s": [0.1, -0.1, 0.0]}, "lag_s must be 3 delays"),
    ({"lag_s": [0.1, 0.1, 0.0], "response": np.ones((5, 3))}, "not both"),
])
def test_ground_law_rejects_a_bad_attitude_model(kw: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        GroundLaw(LAW, ENV, 0.01, "ftc", **kw)


def test_ftc_attitude_key_names_its_three_choices() -> None:
    assert ControlConfig().ftc_attitude == "delay"
    from common.config import ConfigError

    bad = CF.with_overrides(["control.ftc_attitude=true"])
    msg = r"control\.ftc_attitude must be one of delay, response, off; got True"
    with pytest.raises(ConfigError, match=msg):
        ControlConfig.from_section(bad.section("control"))


def test_the_emulated_drones_force_response_lags_on_x_y_more_than_on_z() -> None:
    from common.sim.attitude_response import first_moment_s, force_step_response

    s = force_step_response(P, G, ENV, 0.01, duration_s=1.0)
    m1 = first_moment_s(s, 0.01)
    assert s.shape == (100, 3) and abs(s[-1] - 1).max() < 0.05
    assert 0.08 < m1[0] < 0.25 and abs(m1[0] - m1[1]) < 1e-6 and m1[2] < 0.05


def test_the_attitude_lag_inside_the_delay_free_loop_costs_most_of_its_phase_margin() -> None:
    """The loop the exact ``"response"`` predictor leaves: (K_p + K_d s) A(s) / (m s²)."""
    from common.sim.attitude_response import force_step_response, loop_with_response

    instant = np.ones(50)  # produced at once: the design's own loop (half a period late)
    w_c, pm = loop_with_response(instant, 0.01, P.mass_kg, 5.0, 2.9)
    _, w_ref, pm_ref = delay_margin_s(P.mass_kg, 5.0, 2.9)
    assert w_c == pytest.approx(w_ref, rel=2e-3)
    assert math.degrees(pm) == pytest.approx(math.degrees(pm_ref - w_ref * 0.005), abs=0.1)
    s = force_step_response(P, G, ENV, 0.01, duration_s=1.0)
    _, pm_lag = loop_with_response(s[:, 0], 0.01, P.mass_kg, 5.0, 2.9)
    assert 10 < math.degrees(pm_lag) < 40 < 70 < math.degrees(pm_ref)


@pytest.mark.parametrize(("age_s", "led"), [(0.2, True), (999.9, False)])
def test_the_lead_rolls_over_the_measured_age_but_never_beyond_lead_max_s(
        age_s: float, led: bool) -> None:
    """The reference led over ĥ_up = 0.2 s is the drone 0.2 s ahead; an age beyond
    [control] lead_max_s (1 s) is a fault (a peer's unsettled clock reported ~1000 s and
    the 1000 s rollout stalled the master's loop): the reference is then the drone as it
    is, and no rollout runs."""
    from master.delay_compensation import Compensation

    comp = Compensation(CF.with_overrides(["control.lead=\"on\""]), 0.002)
    assert comp.cfg.lead and comp.shadow is not None and comp.cfg.lead_max_s == 1.0
    comp._ages.append(1e3 * age_s)
    d = build_drone(CF)
    d.armed = True
    s = Sticks(roll=0.0, pitch=-0.5, yaw=0.0, thrust=0.2)
    for _ in range(300):
        d.step(s, 0.001)
    shaped = comp.shape(d, s, 1_000_000_000)
    ahead = float(np.linalg.norm(np.subtract(shaped.xi, d.x[0:3])))
    if led:
        assert ahead > 0.05 and list(comp.lead_s)[-1] == pytest.approx(0.2)
    else:
        assert ahead == 0.0 and list(comp.lead_s)[-1] == 0.0


def test_a_long_lead_takes_at_most_lead_max_steps_and_stays_within_a_centimetre() -> None:
    """ĥ_up = 1 s (lead_max_s) at 2 ms steps would be 500 steps of the virtual drone per
    reference sent (~80 % of a core at 100 Hz here); [control] lead_max_steps (125) makes
    the steps 8 ms instead, and the led position stays within 1 cm of the 1 ms rollout
    with the sticks in a corner."""
    cfg = ControlConfig.from_section(CF.section("control"))
    assert cfg.lead_max_steps == 125
    d, shadow = build_drone(CF), build_drone(CF)
    d.armed = True
    s = Sticks(roll=1.0, pitch=-1.0, yaw=1.0, thrust=0.5)  # climbing: in the air
    for _ in range(300):
        d.step(s, 0.001)
    assert roll_forward(shadow, d, s, 1.0, 0.001) == 1000
    fine = np.array(shadow.x[0:3])
    assert float(np.linalg.norm(fine - np.array(d.x[0:3]))) > 1.0  # the lead moves it
    assert roll_forward(shadow, d, s, 1.0, cfg.lead_dt_s, cfg.lead_max_steps) == 125
    assert float(np.linalg.norm(np.array(shadow.x[0:3]) - fine)) < 0.01
    assert roll_forward(shadow, d, s, 0.2, cfg.lead_dt_s, cfg.lead_max_steps) == 100


def _fly_lead(reanchor_s: float, sticks_at: list[tuple[float, Sticks]],
              ages_ms: list[float]) -> tuple[list[np.ndarray], list[np.ndarray], int, int]:
    """The master's lead over 2 s at 100 Hz, the virtual drone flown with the same sticks
    at 1 ms steps: the references led (``reanchor_s`` as given) and the references a fresh
    rollout gives at each tick, the virtual-drone steps the lead took and its fresh
    rollouts."""
    from master.delay_compensation import Compensation

    comp = Compensation(CF.with_overrides(['control.lead="on"',
                                           f"control.lead_reanchor_s={reanchor_s:g}"]), 0.01)
    fresh = build_drone(CF)
    d = build_drone(CF)
    d.armed = True
    for _ in range(300):  # in the air
        d.step(Sticks(thrust=0.5), 0.001)
    led, exact = [], []
    for k in range(200):
        t = k * 0.01
        s = next(st for t0, st in reversed(sticks_at) if t >= t0)
        comp._ages.append(ages_ms[k % len(ages_ms)])
        shaped = comp.shape(d, s, 10**9 + round(t * 1e9))
        led.append(np.asarray(shaped.xi, dtype=float))
        roll_forward(fresh, d, s, comp.h_up_s, comp.cfg.lead_dt_s, comp.cfg.lead_max_steps)
        exact.append(np.asarray(fresh.x[0:3], dtype=float))
        for _ in range(10):
            d.step(s, 0.001)
    return led, exact, comp.lead_steps, comp.lead_fresh


def test_the_lead_carried_on_while_the_sticks_hold_is_the_fresh_rollout_for_a_tenth() -> None:
    """Constant sticks for 1 s, then a corner: carried on, every reference within 2 mm
    of a fresh rollout's, for about a tenth of the steps; with the carry off
    (lead_reanchor_s = 0) every tick rolls afresh."""
    sticks = [(0.0, Sticks(roll=0.6, pitch=-0.4, thrust=0.1)),
              (1.0, Sticks(roll=-0.8, pitch=0.7, yaw=0.5, thrust=-0.1))]
    ages = [240.0, 260.0, 250.0, 255.0]  # ĥ_up moves a little, as the median does
    led, exact, steps, fresh = _fly_lead(0.2, sticks, ages)
    worst = max(float(np.linalg.norm(a - b)) for a, b in zip(led, exact, strict=True))
    assert worst < 2e-3, worst
    assert 10 <= fresh <= 12  # every 0.2 s and at the corner
    _, _, steps_all, fresh_all = _fly_lead(0.0, sticks, ages)
    assert fresh_all == 200
    assert steps < 0.2 * steps_all, (steps, steps_all)


def test_a_stick_change_starts_a_fresh_rollout_at_once() -> None:
    sticks = [(0.0, Sticks(pitch=-0.5)), (0.5, Sticks(pitch=0.5))]
    led, exact, _, fresh = _fly_lead(10.0, sticks, [250.0])  # carry for ever, but
    assert fresh == 2                                       # the stick change re-anchors
    assert float(np.linalg.norm(led[50] - exact[50])) < 1e-9  # the change: a fresh rollout
    assert float(np.linalg.norm(led[49] - exact[49])) > 0.0  # the tick before: carried on


def test_lead_auto_leads_nothing_on_a_short_link_all_from_lead_auto_ms_and_is_continuous(
        ) -> None:
    """[control] lead = "auto" (the default): no lead below lead_auto_ms/2 of ĥ_up (the
    thesis's scheme on a link of a few ms), all of ĥ_up from lead_auto_ms, linear between,
    so the led reference moves with ĥ_up without a step; never in ground control, where
    the predictor compensates."""
    from common.control.ground_loop import lead_horizon_s
    from master.delay_compensation import Compensation

    auto = 0.03
    assert lead_horizon_s(0.010, "auto", auto) == 0.0
    assert lead_horizon_s(0.0225, "auto", auto) == pytest.approx(0.5 * 0.0225)
    assert lead_horizon_s(0.2, "auto", auto) == 0.2
    assert lead_horizon_s(0.010, "on", auto) == 0.010 and lead_horizon_s(0.2, "off", auto) == 0
    h = np.linspace(0.0, 0.1, 2001)
    assert np.max(np.abs(np.diff([lead_horizon_s(x, "auto", auto) for x in h]))) < 2.1e-4

    d = build_drone(CF)
    d.armed = True
    s = Sticks(roll=0.0, pitch=-0.5, yaw=0.0, thrust=0.2)
    for _ in range(300):
        d.step(s, 0.001)
    ahead = {}
    for mode in ("onboard", "ground"):
        for age_ms in (10.0, 200.0):
            comp = Compensation(CF.with_overrides([f'control.mode="{mode}"']), 0.002)
            assert comp.cfg.lead == "auto"
            comp._ages.append(age_ms)
            shaped = comp.shape(d, s, 1_000_000_000)
            ahead[mode, age_ms] = float(np.linalg.norm(np.subtract(shaped.xi, d.x[0:3])))
    assert ahead["onboard", 10.0] == 0.0 and ahead["onboard", 200.0] > 0.05
    assert ahead["ground", 10.0] == 0.0 and ahead["ground", 200.0] == 0.0
