"""Tactile cue: rumble strength grows with ‖e‖ beyond a threshold, a distinct pattern on
a failsafe, off (logged once) when the joystick cannot rumble (design §11).

The device tests run SDL's virtual joystick (SDL ≥ 2.24: SDL_JoystickAttachVirtualEx
with a Rumble callback, through pygame's bundled SDL) in a child process, so what SDL
asks the "motors" for is observed exactly."""

from __future__ import annotations

import itertools
import json
import logging
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from common.config import ConfigFile
from master.pilots.rumble import (
    RumbleConfig,
    TactileCue,
    build_tactile_cue,
    error_strength,
    failsafe_kind,
    obstacle_pulse,
)

REPO = Path(__file__).resolve().parents[2]
CFG = RumbleConfig()  # threshold 0.15 m, full 0.6 m, min strength 0.2, high ratio 0.5


def test_strength_is_zero_below_the_threshold_and_grows_to_full() -> None:
    assert error_strength(0.0, CFG) == 0.0 and error_strength(0.15, CFG) == 0.0
    assert error_strength(None, CFG) == 0.0 and error_strength(float("nan"), CFG) == 0.0
    assert error_strength(0.1500001, CFG) == pytest.approx(0.2, abs=1e-5)
    assert error_strength(0.375, CFG) == pytest.approx(0.2 + 0.8 * 0.5)
    assert error_strength(0.6, CFG) == 1.0 and error_strength(3.0, CFG) == 1.0
    e = np.linspace(0.15, 1.0, 200)
    s = [error_strength(x, CFG) for x in e]
    assert np.all(np.diff(s) >= 0)


def test_failsafe_kinds() -> None:
    assert failsafe_kind("ok", "up") is None
    assert failsafe_kind("link_lost_hold", "up") == "hold"
    assert failsafe_kind("master_restart", "up") == "hold"
    assert failsafe_kind("ok", "down") == "hold"    # the master hears nothing
    assert failsafe_kind("link_lost_land", "down") == "landing"


class FakeJoystick:
    def __init__(self, supported: bool = True) -> None:
        self.supported = supported
        self.calls: list[tuple[float, float, int]] = []
        self.stops = 0

    def rumble(self, low_frequency: float, high_frequency: float, duration: int) -> bool:
        self.calls.append((low_frequency, high_frequency, duration))
        return self.supported

    def stop_rumble(self) -> None:
        self.stops += 1


def test_near_a_known_obstacle_the_cue_pulses_faster_and_stronger_as_the_gap_closes(
        ) -> None:
    """Like a parking sensor: nothing beyond rumble_obstacle_m (1 m), then pulses of half
    a period, 2 Hz at 1 m to 8 Hz at contact, stronger when nearer; the failsafe pattern
    still wins, and a larger position error's level wins over a weak pulse."""
    def pulses(d_m: float) -> tuple[int, float]:
        on = [obstacle_pulse(d_m, k * 1e-3, CFG) for k in range(1000)]  # 1 s
        starts = sum(1 for a, b in itertools.pairwise(on) if a == 0 < b) + (on[0] > 0)
        return starts, max(on)
    assert pulses(1.2) == (0, 0.0) and obstacle_pulse(None, 0.0, CFG) == 0.0
    far, mid, near = pulses(0.9), pulses(0.5), pulses(0.05)
    assert far[0] == 3 and mid[0] == 5 and near[0] == 8  # 2.6, 5 and 7.7 Hz
    assert far[1] < mid[1] < near[1] <= 1.0
    cue = TactileCue(CFG, FakeJoystick())
    assert cue.wanted(0.0, None, obstacle_m=0.3).cause == "obstacle"
    assert cue.wanted(0.0, None, "link_lost_hold", "down", obstacle_m=0.3).cause != "obstacle"
    assert cue.wanted(0.0, 0.6, obstacle_m=0.9).cause == "error"  # full error > weak pulse
    js = FakeJoystick()
    cue = TactileCue(CFG, js)
    cue.on_tick(0.0, "joystick", None, "ok", "up", 0.2)
    assert js.calls and js.calls[-1][0] == pytest.approx(obstacle_pulse(0.2, 0.0, CFG))


def test_cue_follows_the_session_and_stops_when_the_error_is_small() -> None:
    js = FakeJoystick()
    cue = TactileCue(CFG, js)
    rep = SimpleNamespace(failsafe="ok")
    s = SimpleNamespace(pilot=SimpleNamespace(name="joystick"), error=np.array([0.3, 0, 0.4]),
                        phantom=SimpleNamespace(report=rep), link_state="up", t=0.0)

    def tick() -> None:
        cue.on_tick(s.t, s.pilot.name, s.error, s.phantom.report.failsafe, s.link_state)

    tick()                                   # ‖e‖ = 0.5 m
    assert js.calls[-1][0] == pytest.approx(error_strength(0.5, CFG))
    assert js.calls[-1][1] == pytest.approx(0.5 * error_strength(0.5, CFG))
    assert js.calls[-1][2] == 300
    n = len(js.calls)
    s.t = 0.05
    tick()                                   # same, not yet due: nothing sent
    assert len(js.calls) == n
    s.t = 0.11
    tick()                                   # renewed before it runs out
    assert len(js.calls) == n + 1
    s.error = np.array([0.01, 0, 0])
    tick()
    assert js.stops == 1 and cue.requests[-1].cause == "off"


def test_an_unsupported_joystick_turns_the_cue_off_and_says_so_once(
        caplog: pytest.LogCaptureFixture) -> None:
    js = FakeJoystick(supported=False)
    cue = TactileCue(CFG, js, "'Pad'")
    with caplog.at_level(logging.WARNING, logger="master.pilots.rumble"):
        for k in range(20):
            cue.update(0.2 * k, 0.5)
    assert len(js.calls) == 1 and not cue.active
    assert [r.message for r in caplog.records] == [
        "tactile cue off: 'Pad' cannot rumble (SDL_JoystickRumble is not supported by the "
        "device)"]



class OldPygameJoystick:
    """A joystick of a pygame before 2.0.2: no ``rumble`` / ``stop_rumble``."""

    def get_name(self) -> str:
        return "Pad"


def test_a_joystick_type_without_rumble_gets_no_cue_and_the_log_says_so_once(
        caplog: pytest.LogCaptureFixture) -> None:
    cf = ConfigFile.from_dict({})
    with caplog.at_level(logging.WARNING, logger="master.pilots.rumble"):
        cue = build_tactile_cue(cf, OldPygameJoystick(), "'Pad'")
        for k in range(20):
            assert cue.update(0.2 * k, 0.5) is None
    assert not cue.active and cue.device is None
    assert [r.message for r in caplog.records] == [
        "tactile cue off: 'Pad' cannot rumble (this pygame has no Joystick.rumble)"]
    js = FakeJoystick()
    cue = build_tactile_cue(cf, js, "'Pad'")
    assert cue.active and cue.device is js
    off = build_tactile_cue(ConfigFile.from_dict({"joystick": {"rumble": False}}),
                            OldPygameJoystick(), "'Pad'")
    assert not off.active and len(caplog.records) == 1  # disabled: nothing to say

VIRTUAL_PAD = r'''
import ctypes, glob, json, logging, os, sys
os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ["SDL_AUDIODRIVER"] = "dummy"
import pygame
from master.pilots.rumble import RumbleConfig, TactileCue
lib = glob.glob(os.path.join(os.path.dirname(pygame.__file__), "..", "pygame.libs",
                             "libSDL2-2*"))[0]
sdl = ctypes.CDLL(lib)
pygame.display.init()
pygame.joystick.init()
RUMBLE = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_uint16, ctypes.c_uint16)
class Desc(ctypes.Structure):  # SDL_VirtualJoystickDesc, SDL_VIRTUAL_JOYSTICK_DESC_VERSION 1
    _fields_ = [("version", ctypes.c_uint16), ("type", ctypes.c_uint16),
                ("naxes", ctypes.c_uint16), ("nbuttons", ctypes.c_uint16),
                ("nhats", ctypes.c_uint16), ("vendor_id", ctypes.c_uint16),
                ("product_id", ctypes.c_uint16), ("padding", ctypes.c_uint16),
                ("button_mask", ctypes.c_uint32), ("axis_mask", ctypes.c_uint32),
                ("name", ctypes.c_char_p), ("userdata", ctypes.c_void_p),
                ("Update", ctypes.c_void_p), ("SetPlayerIndex", ctypes.c_void_p),
                ("Rumble", RUMBLE), ("RumbleTriggers", ctypes.c_void_p),
                ("SetLED", ctypes.c_void_p), ("SendEffect", ctypes.c_void_p)]
motors = []
cb = RUMBLE(lambda ud, lo, hi: motors.append((lo, hi)) or 0)
with_rumble = sys.argv[1] == "rumble"
d = Desc(version=1, type=1, naxes=6, nbuttons=12, name=b"Virtual Pad")
if with_rumble:
    d.Rumble = cb
sdl.SDL_JoystickAttachVirtualEx.argtypes = [ctypes.POINTER(Desc)]
idx = sdl.SDL_JoystickAttachVirtualEx(ctypes.byref(d))
assert idx >= 0, "SDL_JoystickAttachVirtualEx failed"
js = pygame.joystick.Joystick(idx)
js.init()
logging.basicConfig(level=logging.INFO, stream=sys.stderr)
cue = TactileCue(RumbleConfig(), js, repr(js.get_name()))
out = {"sdl": list(pygame.get_sdl_version()), "steps": []}
t = 0.0
for e, fs, link in ((0.10, "ok", "up"), (0.30, "ok", "up"), (0.90, "ok", "up"),
                    (0.90, "link_lost_hold", "up"), (0.90, "link_lost_land", "down")):
    n = len(motors)
    sent = cue.update(t, e, fs, link)
    out["steps"].append({"e": e, "failsafe": fs, "sent": None if sent is None else
                         [sent.low, sent.high, sent.cause], "motors": motors[n:]})
    t += 1.0
print(json.dumps(out))
'''


def _virtual_pad(kind: str) -> tuple[dict, str]:
    env = {**os.environ, "PYTHONPATH": str(REPO), "PYGAME_HIDE_SUPPORT_PROMPT": "1"}
    r = subprocess.run([sys.executable, "-c", VIRTUAL_PAD, kind], cwd=REPO, env=env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1]), r.stderr


@pytest.mark.slow
def test_sdl_virtual_joystick_receives_the_strengths_of_three_errors_and_a_failsafe(
        ) -> None:
    out, _ = _virtual_pad("rumble")
    assert tuple(out["sdl"]) >= (2, 24, 0), "SDL_VirtualJoystickDesc.Rumble needs SDL 2.24"
    below, mid, high, hold, land = out["steps"]
    u16 = lambda s: int(s * 0xFFFF)  # noqa: E731  (pygame's scaling to SDL's Uint16)
    assert below["motors"] == [] and below["sent"] is None           # ≤ threshold: quiet
    s_mid = error_strength(0.30, CFG)
    assert mid["motors"] == [[u16(s_mid), u16(0.5 * s_mid)]]         # ≈ 0.47, 0.23
    assert high["motors"] == [[0xFFFF, u16(0.5)]]                    # beyond full: 1.0
    assert u16(s_mid) < 0xFFFF and s_mid > CFG.min_strength
    # failsafe: a pattern no error level gives (high motor alone; then both at full)
    assert hold["sent"][2] == "hold" and hold["motors"] == [[0, 0xFFFF]]
    assert land["sent"][2] == "landing" and land["motors"] == [[0xFFFF, 0xFFFF]]


@pytest.mark.slow
def test_sdl_virtual_joystick_without_motors_turns_the_cue_off() -> None:
    out, err = _virtual_pad("plain")
    assert all(s["sent"] is None for s in out["steps"])
    assert err.count("tactile cue off: 'Virtual Pad' cannot rumble") == 1, err
