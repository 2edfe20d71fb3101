"""Chapter-4 drone scenarios, shortened (dt = 0.01 s): pre ≥ 5× closer to shifted free
than delay; divergence measured; analytic margin reported next to the outcome."""

from dataclasses import replace
from pathlib import Path

import pytest

from lab.experiments import euler_lagrange_path as elp
from lab.experiments import quaternion_scenarios as qs

DT = 0.01


def _quick(sc, duration_s):
    return replace(sc, dt_s=DT, duration_s=duration_s)


def _row(module, sc, tmp_path: Path):
    return module.run_scenario(sc, tmp_path, quick=False, **(
        {"figures": False} if module is qs else {}))[0]


CASES = [
    (elp, _quick(elp.LONGITUDINAL, 15.0)),
    (elp, _quick(elp.ALTITUDE, 12.0)),
    (elp, _quick(elp.EL_SQUARE_PATH, 20.0)),
    (qs, _quick(qs.TRANSLATION_1KG, 20.0)),
    (qs, _quick(qs.ATTITUDE, 20.0)),
    (qs, _quick(qs.SQUARE_PATH, 20.0)),
]


@pytest.mark.slow
@pytest.mark.untimed  # seconds of CPU, no timing: make test's idle lane, not test-fast
@pytest.mark.parametrize(("module", "sc"), CASES, ids=[c[1].name for c in CASES])
def test_predictor_is_five_times_closer_and_margin_agrees(module, sc, tmp_path, monkeypatch):
    if module is elp:   # figures are not what is tested here
        monkeypatch.setattr(elp, "time_figure", lambda *a, **k: None)
        monkeypatch.setattr(elp, "path_figure_3d", lambda *a, **k: None)
    row = _row(module, sc, tmp_path)
    assert row.rms_pre_m * 5 <= row.rms_delay_m, row
    assert not row.pre_diverged
    # the analytic margin of the linearised loop predicts the measured outcome
    assert row.agrees_with_margin, row


def test_quaternion_translation_at_h1_05_diverges_without_predictor(tmp_path):
    row = qs.run_scenario(_quick(qs.TRANSLATION, 12.0), tmp_path, figures=False)[0]
    assert row.delay_diverged
    assert row.rms_pre_m * 5 <= row.rms_delay_m and not row.pre_diverged
    assert row.agrees_with_margin
    assert row.analytic_margins_s["x"] == pytest.approx(0.31, abs=0.01)
    assert row.analytic_margin_s < 0.5
