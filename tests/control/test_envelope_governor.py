"""Envelope governor of the virtual drone (common/control/envelope_governor.py, design §8):
limits hold under slammed sticks, walls are braked for, never hit, the output is
continuous, and far from every limit the sticks pass through unchanged."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.config import ConfigError, ConfigFile
from common.control.envelope import Envelope
from common.control.envelope_governor import (
    F_ACCEL_XY,
    F_SPEED_XY,
    F_TILT,
    F_WALL,
    LIMITS,
    EnvelopeGovernor,
    GovernorConfig,
    Walls,
    active_limits,
    attitude_lag_s,
    braking_curve,
)
from common.control.virtual_pid import Sticks, VirtualPID, VirtualPIDGains
from common.control.workspace import Box, Workspace
from common.models.params import QuadParams
from master.build import build_drone, build_envelope
from master.virtual_drone import VirtualDrone
from tests.support.continuity import assert_continuous

CF = ConfigFile.load("configs/default.toml")
P = QuadParams.from_section(CF.section("vehicle"))
GAINS = VirtualPIDGains.from_section(CF.section("virtual"))
ENV, GCFG = build_envelope(CF)
WS = Workspace.from_section(CF.section("workspace"))
BIG = Workspace(Box(np.array([-1e4, 0.0, -1e4]), np.array([1e4, 1e4, 1e4])))
T_MAX = 4 * P.rotors.f_max_N
DT = 1e-3


def governor(ws: Workspace = WS) -> EnvelopeGovernor:
    return EnvelopeGovernor(ENV, ws, GAINS, T_MAX, GCFG)


def pid() -> VirtualPID:
    return VirtualPID(GAINS, P.mass_kg, P.g, thrust_max_N=T_MAX)


def state(p=(0.0, 1.5, 0.0), v=(0.0, 0.0, 0.0), yaw: float = 0.0, tilt=(0.0, 0.0),
          omega=(0.0, 0.0, 0.0)) -> list[float]:
    """13-state in V: position, velocity, q = yaw ⊗ small tilt (roll, pitch), body rate."""
    from common.control.virtual_pid import _qmul, desired_tilt

    qy = (math.cos(yaw / 2), 0.0, math.sin(yaw / 2), 0.0)
    q = _qmul(qy, desired_tilt(*tilt))
    return [*p, *v, *q, *omega]


def drone(ws: Workspace = WS, p=(0.0, 1.5, 0.0), yaw: float = 0.0) -> VirtualDrone:
    d = VirtualDrone(P, pid(), ws, p, yaw, envelope=ENV, governor_config=GCFG)
    d.armed = True
    return d


def fly(d: VirtualDrone, sticks: Sticks, duration_s: float) -> np.ndarray:
    X = np.empty((round(duration_s / DT), 13))
    for i in range(len(X)):
        d.step(sticks, DT)
        X[i] = d.x
    return X


# -- the braking curve ---------------------------------------------------------------------
def test_the_braking_curve_stays_below_sqrt_2ad_is_zero_at_the_wall_and_odd() -> None:
    a, c = ENV.brake_accel_m_s2, GCFG.wall_blend_speed_m_s
    for d in np.linspace(0.0, 8.0, 161):
        v, dv = braking_curve(float(d), a, c)
        assert 0.0 <= v <= ENV.braking_speed(float(d)) + 1e-12
        assert dv == pytest.approx(a / math.sqrt(2 * a * d + c * c))
        assert braking_curve(-float(d), a, c)[0] == pytest.approx(-v)
    assert braking_curve(0.0, a, c) == (0.0, a / c)
    # never more than c below sqrt(2 a d)
    for d in (0.01, 0.5, 2.0, 8.0, 100.0):
        assert braking_curve(d, a, c)[0] >= ENV.braking_speed(d) - c


# -- pass-through -----------------------------------------------------------------------
def test_far_from_every_limit_the_sticks_pass_through_unchanged() -> None:
    gov, p = governor(), pid()
    rng = np.random.default_rng(1)
    for _ in range(300):
        x = state(p=(rng.uniform(-1.5, 1.5), rng.uniform(1.0, 1.8), rng.uniform(-1.5, 1.5)),
                  v=(rng.uniform(-0.8, 0.8), rng.uniform(-0.3, 0.3), rng.uniform(-0.8, 0.8)),
                  yaw=rng.uniform(-3, 3), tilt=tuple(rng.uniform(-0.3, 0.3, 2)),
                  omega=tuple(rng.uniform(-0.5, 0.5, 3)))
        s = Sticks(*rng.uniform(-0.3, 0.3, 2), rng.uniform(-1, 1), rng.uniform(-0.2, 0.2))
        gov.z[0] = 9.81 * GAINS.thrust_authority * s.thrust   # the thrust stick held
        phi, theta, wd, T, flags = gov(s, x, DT)
        assert flags == 0, active_limits(flags)
        assert (phi, theta, wd) == p.desired_angles(s)
        assert T == p.thrust_for(s.thrust, x[6:10])


def test_the_scripted_square_flies_as_without_the_governor() -> None:
    from lab.offline import fly as fly_pilot

    plain = VirtualDrone(P, pid(), WS)
    governed = build_drone(CF)
    a = fly_pilot(CF, "square", 40.0, drone=plain)
    b = fly_pilot(CF, "square", 40.0, drone=governed)
    assert np.abs(a.positions - b.positions).max() < 1e-3
    t = governed.time_at_limits_s
    # only the take-off ramp (jerk) and the touchdown (floor) may touch a limit
    assert t["jerk_z"] + t["floor"] < 0.5
    assert all(t[k] == 0.0 for k in LIMITS if k not in ("jerk_z", "floor")), t
    assert governed.box_clamps == 0


# -- limits under slammed sticks ---------------------------------------------------------
def test_a_held_stick_holds_the_drone_at_the_speed_limit() -> None:
    d = drone(BIG, p=(0.0, 100.0, 0.0))
    X = fly(d, Sticks(roll=1.0, pitch=1.0), 6.0)
    v = np.hypot(X[:, 3], X[:, 5])
    assert v.max() <= 1.02 * ENV.speed_max_xy_m_s
    assert v[-1000:] == pytest.approx(ENV.speed_max_xy_m_s, rel=0.01)
    assert d.time_at_limits_s["speed_xy"] > 3.0 and d.time_at_limits_s["accel_xy"] > 0.5
    up = fly(d, Sticks(thrust=1.0), 3.0)[:, 4]
    assert up.max() <= 1.02 * ENV.speed_max_up_m_s
    assert up[-500:] == pytest.approx(ENV.speed_max_up_m_s, rel=0.01)
    down = fly(d, Sticks(thrust=-1.0), 3.0)[:, 4]
    assert -down.min() <= 1.02 * ENV.speed_max_down_m_s
    assert -down[-500:] == pytest.approx(ENV.speed_max_down_m_s, rel=0.01)


@pytest.mark.parametrize("yaw_stick", [0.0, 1.0])
def test_a_slammed_stick_toward_a_wall_brakes_along_sqrt_2ad_and_stops_at_it(
        yaw_stick: float) -> None:
    """Full stick toward +x from 0.7 m off the far wall, also while yawing at the full
    yaw rate (the pilot keeps aiming at +x in V: pitch/roll follow the heading)."""
    walls = Walls.of(WS, ENV.box_margin_m)
    d = drone(p=(-3.0, 1.5, 0.0))
    X = np.empty((8000, 13))
    for i in range(len(X)):
        psi = 2 * math.atan2(d.x[8], d.x[6])
        # +x in V seen from the yaw frame is (cos ψ, sin ψ): pitch − → +x', roll + → +z'
        d.step(Sticks(roll=math.sin(psi), pitch=-math.cos(psi), yaw=yaw_stick), DT)
        X[i] = d.x
    dist = walls.x_hi - X[:, 0]
    u = X[:, 3]
    assert X[-1, 0] == pytest.approx(walls.x_hi, abs=0.01)         # pressed to the wall
    assert dist.min() > -0.01                                        # never through it
    approach = u - np.array([ENV.braking_speed(max(float(s), 0.0)) for s in dist])
    assert approach.max() < 0.01                                     # u ≤ sqrt(2 a d)
    assert d.time_at_limits_s["wall"] > 1.0 and d.box_clamps == 0
    # no jump: positions move by v dt, velocities by at most a few m/s² · dt
    dv = np.abs(np.diff(X[:, 3:6], axis=0)).max()
    assert dv < 10.0 * DT
    dp = np.abs(np.diff(X[:, 0:3], axis=0)).max()
    assert dp < 1.05 * ENV.speed_max_xy_m_s * DT


def test_the_ceiling_is_braked_for_and_the_floor_is_landed_on() -> None:
    walls = Walls.of(WS, ENV.box_margin_m)
    d = drone(p=(0.0, 0.0, 0.0))
    fly(d, Sticks(thrust=-1.0), 0.5)
    assert d.on_ground
    X = fly(d, Sticks(thrust=1.0), 5.0)
    assert X[:, 1].max() < walls.y_ceiling + 0.01 and X[-1, 1] > walls.y_ceiling - 0.02
    assert d.time_at_limits_s["wall"] > 0.5 and d.box_clamps == 0
    vy_before_touchdown = None
    for _ in range(6000):
        vy = d.x[4]
        d.step(Sticks(thrust=-1.0), DT)
        if d.on_ground:
            vy_before_touchdown = vy
            break
    assert vy_before_touchdown is not None, "never landed"
    assert -vy_before_touchdown <= GCFG.touchdown_speed_m_s + 0.02
    assert d.time_at_limits_s["floor"] > 0.5
    fly(d, Sticks(thrust=-1.0), 1.0)                  # rests on the floor, level
    assert d.on_ground and d.x[4] == 0.0 and d.tilt_rad() == 0.0
    fly(d, Sticks(thrust=1.0), 1.0)                   # and takes off again
    assert d.x[1] > 0.3


def test_diagonal_full_sticks_stay_within_the_tilt_and_thrust_limits() -> None:
    gov = governor(BIG)
    x = state(p=(0.0, 100.0, 0.0))
    for r in (-1.0, 1.0):
        for pt in (-1.0, 1.0):
            for th in (-1.0, 0.0, 1.0):
                gov.reset()
                for _ in range(200):  # let the thrust ramp settle
                    phi, theta, _, T, flags = gov(Sticks(r, pt, 0.0, th), x, DT)
                # body up axis of the output tilt (3.4): cos tilt = cos θ cos φ
                tilt = math.acos(math.cos(theta) * math.cos(phi))
                assert tilt <= ENV.tilt_max_rad + 1e-12
                assert T <= ENV.thrust_usable_N + 1e-12
                a_h = (T * math.cos(tilt) / P.mass_kg) * math.tan(tilt)
                assert a_h <= ENV.accel_max_xy_m_s2 + 1e-9
                assert flags & F_ACCEL_XY


def test_full_thrust_at_full_tilt_no_longer_exceeds_the_real_vehicles_thrust() -> None:
    """Without the governor the tilt-compensated full stick asks for more than T/W = 2."""
    p = pid()
    q_tilted = state(tilt=(GAINS.max_tilt_rad, 0.0))[6:10]
    assert p.thrust_for(1.0, q_tilted) > ENV.thrust_usable_N      # the old problem
    gov = governor(BIG)
    x = state(p=(0.0, 100.0, 0.0), tilt=(GAINS.max_tilt_rad, 0.0))
    for _ in range(300):
        T = gov(Sticks(roll=1.0, thrust=1.0), x, DT)[3]
    assert T <= ENV.thrust_usable_N
    assert T * math.cos(GAINS.max_tilt_rad) / P.mass_kg - P.g == pytest.approx(
        ENV.accel_max_z_m_s2, rel=1e-9)


# -- continuity ---------------------------------------------------------------------------
def _outputs(gov: EnvelopeGovernor, s: Sticks, x: list[float], z: list[float]) -> np.ndarray:
    gov.z[:] = z
    phi, theta, wd, T, _ = gov(s, x, DT)
    return np.array([phi, theta, wd, T])


@pytest.mark.slow
@pytest.mark.untimed  # seconds of CPU, no timing: make test's idle lane, not test-fast
def test_the_output_is_continuous_in_the_sticks_and_the_state() -> None:
    """Sweeps of each stick and of the position/velocity across the onsets of the limits
    (walls, speed, acceleration, ceiling, floor): no step between neighbouring inputs."""
    gov = governor()
    walls = Walls.of(WS, ENV.box_margin_m)
    z0 = [0.0, 0.0, 0.0, 0.0, 0.0]
    cases = [
        state(p=(walls.x_hi - 0.4, 1.5, 0.0), v=(1.5, 0.0, 0.3)),      # braking for a wall
        state(p=(0.0, 1.5, walls.z_lo + 0.05), v=(2.5, 0.0, -0.2), yaw=0.7),
        state(p=(0.0, 1.5, 0.0), v=(2.9, 0.0, 0.4), yaw=-1.0),          # speed limit
        state(p=(0.0, walls.y_ceiling - 0.2, 0.0), v=(0.0, 0.8, 0.0)),  # ceiling
        state(p=(0.0, 0.15, 0.0), v=(0.0, -0.7, 0.0)),                  # floor
        state(p=(1.0, 1.0, 1.0), v=(0.1, 0.1, 0.1), tilt=(0.4, -0.3), omega=(1, 2, -1)),
    ]
    for x in cases:   # stick step 5e-4
        assert_continuous(lambda s, xx: _outputs(gov, s, xx, z0), x,
                          base_sticks=(0.3, -0.6, 0.2, 0.5), stick_points=4001,
                          stick_tol=0.02, state_sticks=Sticks(1.0, -1.0, 0.5, 1.0),
                          state_tol=0.02)


def test_random_perturbations_move_the_output_by_a_bounded_amount() -> None:
    gov = governor()
    rng = np.random.default_rng(7)
    eps = 1e-7
    for _ in range(2000):
        x = state(p=(rng.uniform(-4.2, 4.2), rng.uniform(-0.1, 3.2), rng.uniform(-4.2, 4.2)),
                  v=tuple(rng.uniform(-3.5, 3.5, 3)), yaw=rng.uniform(-3.2, 3.2),
                  tilt=tuple(rng.uniform(-0.6, 0.6, 2)), omega=tuple(rng.uniform(-3, 3, 3)))
        z = [rng.uniform(-3, 3), rng.uniform(-2, 2), rng.uniform(-2, 2),
             rng.uniform(-4, 4), rng.uniform(-4, 4)]
        s = rng.choice([-1.0, -0.5, 0.0, 0.5, 1.0], 4)
        a = _outputs(gov, Sticks(*s), x, z)
        dx = list(np.array(x) + rng.normal(scale=eps, size=13))
        ds = s + rng.normal(scale=eps, size=4)
        b = _outputs(gov, Sticks(*ds), dx, list(np.array(z) + rng.normal(scale=eps, size=5)))
        assert np.abs(a - b).max() < 1e4 * eps, (x, s, a, b)


# -- configuration and helpers ------------------------------------------------------------
def test_the_attitude_lag_is_the_mean_delay_kd_over_kp_of_the_tilt_loop() -> None:
    assert attitude_lag_s(GAINS) == pytest.approx(max(0.144 / 0.86, 0.108 / 0.65))


def test_config_keys_are_read_and_misfits_are_refused() -> None:
    cf = CF.with_overrides(["envelope.touchdown_speed_m_s=0.5",
                            "envelope.jerk_max_z_m_s3=20.0"])
    _, g = build_envelope(cf)
    assert g.touchdown_speed_m_s == 0.5 and g.jerk_max_z_m_s3 == 20.0
    with pytest.raises(ConfigError, match="jerk_max_z_m_s3"):
        build_envelope(CF.with_overrides(["envelope.jerk_max_z_m_s3=0"]))
    with pytest.raises(ConfigError, match="box_margin_m"):
        build_drone(CF.with_overrides(["envelope.box_margin_m=5.0"]))
    with pytest.raises(ConfigError, match="tilt_compensation"):
        build_drone(CF.with_overrides(["virtual.tilt_compensation=false"]))
    with pytest.raises(ValueError, match="accel_max_z"):
        EnvelopeGovernor(Envelope(P.mass_kg, P.g, T_MAX, accel_max_z_m_s2=10.0), WS, GAINS)
    with pytest.raises(ValueError, match="speed_gain_xy"):
        EnvelopeGovernor(ENV, WS, GAINS, config=GovernorConfig(speed_gain_xy_1_s=1.0))


def test_flag_names_follow_the_bits() -> None:
    assert active_limits(F_WALL | F_SPEED_XY | F_TILT) == ["speed_xy", "wall", "tilt"]
    assert active_limits(0) == []
    assert len(LIMITS) == len(set(LIMITS))
