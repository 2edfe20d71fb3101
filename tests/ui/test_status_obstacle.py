"""The page's obstacle cues (issue 20): the Obstacle row and the AVOIDING pill say what the
master's avoidance knows and does, and nothing while it knows no obstacle."""

from __future__ import annotations

import numpy as np

from master.ui.panels.status import banner_html, status_html
from master.ui.snapshot import UiSnapshot

BASE = dict(t_s=0.0, virtual_position=np.zeros(3))


def _row(html: str, label: str) -> str:
    cell = html.split(f'data-field="{label}"', 1)[1]
    return cell.split(">", 1)[1].split("</td>", 1)[0]


def test_the_obstacle_row_gives_the_distance_and_says_when_the_avoidance_acts() -> None:
    assert _row(status_html(UiSnapshot(**BASE)), "Obstacle") == "—"
    assert _row(status_html(None), "Obstacle") == "—"
    assert _row(status_html(UiSnapshot(**BASE, obstacle_m=1.234)), "Obstacle") == "1.23 m"
    acting = _row(status_html(UiSnapshot(**BASE, obstacle_m=0.52, avoiding=True)), "Obstacle")
    assert "0.52 m · avoiding" in acting and "color:" in acting


def test_the_avoiding_pill_shows_only_while_the_avoidance_acts() -> None:
    assert 'data-field="Avoidance"' not in banner_html(UiSnapshot(**BASE, obstacle_m=0.6))
    assert 'data-field="Avoidance"' not in banner_html(None)
    html = banner_html(UiSnapshot(**BASE, obstacle_m=0.5, avoiding=True))
    assert 'data-field="Avoidance"' in html and "AVOIDING" in html
