"""``python -m lab.plots.delay``: the predictive display's figure, and a flight that has
none to draw."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lab.plots import delay


def _flight(tmp_path: Path, samples: int) -> Path:
    """A summary and its two timelines as a ``--spawn-slave --summary`` flight leaves them."""
    summary = tmp_path / "pred.json"
    summary.write_text(json.dumps({"one_way_ms_up_p50": 150.0, "link_delay": {}}))
    t_ns = np.arange(samples, dtype=np.int64) * 10_000_000
    xi = np.column_stack([np.sin(t_ns / 1e9), np.zeros(samples), np.ones(samples)])
    np.savez_compressed(summary.with_suffix(".phantoms.npz"), t_ns=t_ns, pred_v=xi,
                        delayed_v=xi)
    np.savez_compressed(summary.with_suffix(".slave.truth.npz"), t_ns=t_ns, xi_r=xi)
    return summary


def test_a_counted_flight_gives_its_figure(tmp_path: Path) -> None:
    out = tmp_path / "fig.png"
    assert delay.main([str(_flight(tmp_path, 300)), "--out", str(out),
                       "--window", "0.5", "2.5"]) == 0
    assert out.stat().st_size > 10_000


def test_a_flight_never_counted_is_told_and_draws_nothing(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "fig.png"
    assert delay.main([str(_flight(tmp_path, 0)), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "has no samples" in err and "--duration" in err, err
    assert not out.exists()
