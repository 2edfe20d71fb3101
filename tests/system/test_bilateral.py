"""Bilateral coupling on the real master session and slave site (lockstep, in-process;
``tests/support/lockstep_sites.py``): the seeded aggressive beginner of design §8 with the
coupling on keeps the max error at most half of what it is off, on a clean link and
with ``delay 250ms 50ms``, the real drone inside the envelope, and the flight lands."""

from __future__ import annotations

import pytest

from tests.support.lockstep_sites import fly

#: Long in-process flights: four lockstep flights of a 20 s beginner (≈ 10 s).
pytestmark = pytest.mark.slow

FLY_S = 20.0
SEED = 21
NO_LEAD = ['control.lead="off"']


@pytest.mark.parametrize("delay_s,jitter_s", [(0.0, 0.0), (0.25, 0.05)],
                         ids=["clean", "delay250ms50ms"])
def test_coupling_halves_the_max_error_of_an_aggressive_pilot(delay_s: float,
                                                              jitter_s: float) -> None:
    # the coupling against none, both without the reference lead (its default, auto,
    # leads at 250 ms: it halves the error the coupling is measured on, and the ratio
    # fell to 1.65 with it)
    off = fly(bilateral=False, delay_s=delay_s, jitter_s=jitter_s, seed=SEED, fly_s=FLY_S,
              extra=NO_LEAD)
    on = fly(bilateral=True, delay_s=delay_s, jitter_s=jitter_s, seed=SEED, fly_s=FLY_S,
             extra=NO_LEAD)
    print(off.as_dict(), on.as_dict(), sep="\n")
    assert off.max_error_m >= 2.0 * on.max_error_m, (off, on)
    assert on.rms_error_m < off.rms_error_m
    assert on.coupled_fraction is not None and on.coupled_fraction > 0.1
    for f in (off, on):  # the real drone inside the envelope (design §8's bounds)
        assert f.max_outside_box_m <= 0.1 and f.max_tilt_deg <= 45.0, f
        assert f.min_flying_altitude_m is not None and f.min_flying_altitude_m > 0.0, f
        assert f.failsafe_events == 0 and f.landed, f
