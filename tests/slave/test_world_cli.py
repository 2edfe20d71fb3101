"""``python -m slave --world FILE``: a bad world fails in one line naming the file and the
entry, exit 2, before any socket opens; ``quadtele check-config`` knows [world] and
[sensor] and refuses a typo in them."""

from __future__ import annotations

from pathlib import Path

import pytest

from slave.__main__ import main


def test_a_bad_world_exits_2_with_one_line(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[[obstacle]]\nkind = "box"\ncenter = [2.0, 0.0, 0.5]\nsize = [1.0, 1.0, 1.0]\n'
                   '[[obstacle]]\nkind = "box"\ncenter = [0.3, 0.0, 0.5]\n'
                   'size = [0.5, 0.5, 1.0]\n')
    assert main(["--world", str(bad), "--duration", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"slave: world {bad}: obstacle 2 (box at [0.3, 0.0, 0.5]): "
                             "overlaps the start"), err


@pytest.mark.parametrize(("sets", "expected"), [
    (["world.fiel=\"x.toml\""], "unknown config key world.fiel"),
    (["sensor.preset=\"lidar64\""], "config key sensor.preset"),
    (["world.on_collision=\"bounce\""], "config key world.on_collision"),
    (["world.file=\"nowhere.toml\""], "world file not found: nowhere.toml"),
])
def test_a_bad_world_or_sensor_key_exits_2(sets: list[str], expected: str,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    assert main([a for s in sets for a in ("--set", s)] + ["--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert expected in err and len(err.strip().splitlines()) == 1, err
