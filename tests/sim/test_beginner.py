"""The seeded beginner pilot (common/sim/beginner.py): determinism, bursts, values."""

from __future__ import annotations

import numpy as np
import pytest

from common.sim.beginner import (
    ROLL_PITCH_ONLY,
    STICKS,
    BeginnerBatch,
    BeginnerPilot,
    BeginnerStyle,
)


def _grid(duration_s: float, dt_s: float = 1e-3) -> np.ndarray:
    return np.arange(0.0, duration_s, dt_s)


def test_same_seed_gives_the_same_sticks_and_another_seed_does_not() -> None:
    a, b, c = BeginnerPilot(7, 40.0), BeginnerPilot(7, 40.0), BeginnerPilot(8, 40.0)
    t = _grid(40.0, 0.01)
    va = np.array([a.values_at(x) for x in t])
    vb = np.array([b.values_at(x) for x in t])
    vc = np.array([c.values_at(x) for x in t])
    assert np.array_equal(va, vb)
    assert not np.array_equal(va, vc)
    assert a == b and a != c


@pytest.mark.parametrize("seed", range(20))
def test_bursts_last_between_0_2_and_1_5_s_except_the_one_cut_at_the_end(seed: int) -> None:
    p = BeginnerPilot(seed, 30.0)
    for stick in STICKS:
        bursts = p.bursts(stick)
        assert len(bursts) >= 5, (stick, bursts)
        for start, end, _ in bursts:
            assert 0.0 < start < 30.0
            if end < 30.0:
                assert 0.2 <= end - start <= 1.5, (stick, start, end)
            else:
                assert end == 30.0 and end - start <= 1.5


@pytest.mark.parametrize("seed", range(10))
def test_sticks_are_full_deflection_or_centred_and_centred_after_the_flight(seed: int) -> None:
    p = BeginnerPilot(seed, 20.0)
    v = np.array([p.values_at(x) for x in _grid(20.0, 0.005)])
    assert set(np.unique(v)) <= {-1.0, 0.0, 1.0}
    # both signs and pauses on every stick
    for k in range(4):
        assert {-1.0, 0.0, 1.0} <= set(np.unique(v[:, k]))
    # a pilot starts from centred sticks and lets go at the end
    assert np.all(p.values_at(0.0) == 0.0)
    for t in (20.0, 20.5, 100.0, -1.0):
        assert np.all(p.values_at(t) == 0.0)
    s = p.sticks_at(3.3)
    assert s.as_tuple() == tuple(p.values_at(3.3))


def test_sticks_move_independently() -> None:
    """Each stick has its own schedule: bursts do not start together."""
    p = BeginnerPilot(1, 40.0)
    starts = [{round(b[0], 9) for b in p.bursts(s)} for s in STICKS]
    for i in range(4):
        for j in range(i + 1, 4):
            assert not (starts[i] & starts[j])


def test_roll_pitch_only_pilot_keeps_yaw_and_thrust_centred_with_the_same_roll_pitch() -> None:
    full = BeginnerPilot(5, 30.0)
    rp = BeginnerPilot(5, 30.0, ROLL_PITCH_ONLY)
    t = _grid(30.0, 0.01)
    vf = np.array([full.values_at(x) for x in t])
    vr = np.array([rp.values_at(x) for x in t])
    assert np.all(vr[:, 2:] == 0.0)
    assert np.array_equal(vr[:, :2], vf[:, :2])


def test_batch_matches_the_single_pilots_on_a_grid() -> None:
    pilots = [BeginnerPilot(s, 12.0 + s, ROLL_PITCH_ONLY if s % 2 else BeginnerStyle())
              for s in range(6)]
    batch = BeginnerBatch(pilots)
    t = np.concatenate([[-0.5], _grid(20.0, 0.0137), [17.0, 18.0, 50.0]])
    v = batch.values_on_grid(t)
    assert v.shape == (len(t), 6, 4)
    ref = np.array([[p.values_at(x) for p in pilots] for x in t])
    assert np.array_equal(v, ref)
    assert np.array_equal(batch.values_at(2.0), np.array([p.values_at(2.0) for p in pilots]))


def test_batch_from_seeds_is_deterministic() -> None:
    a = BeginnerBatch.from_seeds(range(50), 10.0)
    b = BeginnerBatch.from_seeds(range(50), 10.0)
    t = _grid(10.0, 0.01)
    assert np.array_equal(a.values_on_grid(t), b.values_on_grid(t))
    assert a.seeds == list(range(50))


@pytest.mark.parametrize("bad", [dict(burst_s=(0.5, 0.2)), dict(pause_s=(-1.0, 1.0)),
                                 dict(sticks=("throttle",)), dict(sticks=())])
def test_bad_style_is_refused(bad: dict) -> None:
    with pytest.raises(ValueError):
        BeginnerStyle(**bad)


def test_bad_seed_is_refused() -> None:
    with pytest.raises(ValueError, match="seed"):
        BeginnerPilot(-1, 10.0)
