"""World files: the shipped ones load, a bad one is refused in one line naming the file and
the entry, and a random world is the same for the same seed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from common.world.world import World, WorldError

ROOT = Path(__file__).resolve().parents[2]
WORLDS = ROOT / "configs" / "worlds"
LO, HI = np.array([-4.0, -4.0, 0.0]), np.array([4.0, 4.0, 3.0])
KW = {"start": (0.0, 0.0, 0.0), "climb_to_m": 1.0, "radius_m": 0.26}


def load(tmp_path: Path, text: str, **kw: object) -> World:
    p = tmp_path / "w.toml"
    p.write_text(text)
    return World.load(p, LO, HI, **{**KW, **kw})  # type: ignore[arg-type]  # test kwargs


@pytest.mark.parametrize(("name", "count"), [("empty", 0), ("pillars", 8), ("warehouse", 8),
                                             ("clutter", 25)])
def test_the_shipped_worlds_load_and_keep_the_start_clear(name: str, count: int) -> None:
    w = World.load(WORLDS / f"{name}.toml", LO, HI, **KW)  # type: ignore[arg-type]
    assert w.name == name and len(w.obstacles) == count
    for z in np.linspace(0.0, 1.0, 11):  # the take-off column
        d_obs, d_wall, _ = w.distances(np.array([0.0, 0.0, z]))
        assert d_obs > 0.26 and d_wall > 0.26


CYL = 'kind = "cylinder"\ncenter = [2.0, 2.0, 1.0]\nradius = 0.2\nheight = 2.0\n'


@pytest.mark.parametrize(("text", "expected"), [
    ('[[obstacle]]\nkind = "sphere"\ncenter = [1.0, 1.0, 1.0]\n',
     "obstacle 1: unknown kind 'sphere'; kinds: box, cylinder"),
    ('[[obstacle]]\n' + CYL + 'colour = "red"\n',
     "obstacle 1 (cylinder): unknown key 'colour'"),
    ('[[obstacle]]\n' + CYL + '[[obstacle]]\nkind = "box"\ncenter = [1.0, -2.0, 0.5]\n'
     'size = [1.0, -0.5, 1.0]\n', "obstacle 2 (box): size must have every entry > 0"),
    ('[[obstacle]]\nkind = "cylinder"\ncenter = [2.0, 2.0, 1.0]\nradius = -0.2\nheight = 2.0\n',
     "obstacle 1 (cylinder): radius must be > 0, got -0.2"),
    ('[[obstacle]]\nkind = "box"\ncenter = [3.9, 0.0, 0.5]\nsize = [0.5, 0.5, 1.0]\n',
     "obstacle 1 (box at [3.9, 0.0, 0.5]): outside the room"),
    ('[[obstacle]]\nkind = "box"\ncenter = [0.0, 0.0, 2.7]\nsize = [0.5, 0.5, 1.0]\n',
     "obstacle 1 (box at [0.0, 0.0, 2.7]): outside the room"),  # through the ceiling
    ('[[obstacle]]\nkind = "cylinder"\ncenter = [0.3, 0.0, 1.5]\nradius = 0.1\nheight = 3.0\n',
     "obstacle 1 (cylinder at [0.3, 0.0, 1.5]): overlaps the start"),
    ('[[obstacle]]\nkind = "box"\ncenter = [0.0, 0.0, 1.1]\nsize = [0.4, 0.4, 0.2]\n',
     "overlaps the start"),  # above the start, within the take-off climb plus the radius
    ('[[obstacle]]\nkind = "box"\ncenter = [1, 1]\nsize = [0.5, 0.5, 1.0]\n',
     "obstacle 1 (box): center must be 3 finite numbers"),
    ('[[obstacle]]\nkind = "box"\nsize = [0.5, 0.5, 1.0]\n', "obstacle 1 (box): center is missing"),
    ('nmae = "x"\n', "the file: unknown key 'nmae'; did you mean name?"),
    ('[random]\nseed = 1\n', "[random]: count is missing"),
    ('[random]\nseed = 1\ncount = 3\nkinds = ["cone"]\n', "kinds must be a list of box, cylinder"),
    ('[random]\nseed = 1\ncount = 3\nsize_min_m = 7.5\nsize_max_m = 7.9\n',
     "obstacle 1 did not fit the room in 200 draws (seed 1)"),
    ('[[obstacle]\n', "is not valid TOML"),
])
def test_a_bad_world_is_refused_in_one_line_naming_the_file_and_the_entry(
        tmp_path: Path, text: str, expected: str) -> None:
    with pytest.raises(WorldError) as exc:
        load(tmp_path, text)
    msg = str(exc.value)
    assert expected in msg and str(tmp_path / "w.toml") in msg and "\n" not in msg, msg


def test_a_missing_world_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(WorldError, match=r"world file not found: .*nowhere\.toml"):
        World.load(tmp_path / "nowhere.toml", LO, HI)


def test_a_random_world_is_the_same_for_the_same_seed_and_another_for_another(
        tmp_path: Path) -> None:
    text = '[random]\nseed = 4\ncount = 12\n'
    a, b = load(tmp_path, text), load(tmp_path, text)
    assert a.obstacles == b.obstacles and a.seed == 4
    c = load(tmp_path, text, seed=5)  # [world] seed replaces the file's
    assert c.seed == 5 and c.obstacles != a.obstacles
    assert len(c.obstacles) == 12
    for o in c.obstacles:  # every drawn obstacle stands on the floor inside the room
        lo, hi = o.bounds()
        assert np.all(lo >= LO - 1e-9) and np.all(hi <= HI + 1e-9)
        assert lo[2] == pytest.approx(0.0)
