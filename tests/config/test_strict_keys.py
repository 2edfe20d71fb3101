"""Strict configuration: a typo in any section's key — in the file or through ``--set`` —
fails with ONE line naming the file, the key and the nearest valid key (design §12), and
``python -m quadtele.check_config`` validates every section of the shipped files."""

from __future__ import annotations

import re
import socket
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from common.config import ConfigError, ConfigFile
from common.config.check import EXIT_BAD_CONFIG, check_config
from common.config.sections import check_keys, section_keys
from master.sections import SECTIONS as MASTER_SECTIONS
from quadtele.check_config import SECTIONS, main
from slave.sections import SECTIONS as SLAVE_SECTIONS

ROOT = Path(__file__).resolve().parents[2]
DEFAULT = ROOT / "configs" / "default.toml"


def _sections(data: dict, prefix: str = "") -> list[tuple[str, str]]:
    """(section, first key) of every table of a parsed file, sub-tables dotted."""
    out = []
    for name, table in data.items():
        dotted = f"{prefix}{name}"
        scalars = [k for k, v in table.items() if not isinstance(v, dict)]
        if scalars:
            out.append((dotted, scalars[0]))
        out += _sections({k: v for k, v in table.items() if isinstance(v, dict)},
                         prefix=f"{dotted}.")
    return out


DEFAULT_SECTIONS = _sections(tomllib.loads(DEFAULT.read_text()))


def typo(key: str) -> str:
    return key + key[-1]


def test_every_section_of_the_default_file_is_known_with_its_keys():
    data = tomllib.loads(DEFAULT.read_text())
    names = [s for s, _ in DEFAULT_SECTIONS]
    assert {"master", "slave", "pilot", "ui", "impair", "controller.slave"} <= set(names)
    for name in names:
        table = data
        for part in name.split("."):
            table = table[part]
        assert set(table) <= set(section_keys(name, SECTIONS)), name


@pytest.mark.parametrize(("section", "key"), DEFAULT_SECTIONS,
                         ids=[s for s, _ in DEFAULT_SECTIONS])
def test_a_typo_in_a_key_given_by_set_names_file_key_and_suggestion(section, key):
    cf = ConfigFile.load(DEFAULT).with_overrides([f"{section}.{typo(key)}=1"])
    with pytest.raises(ConfigError) as info:
        check_config(cf, SECTIONS)
    assert str(info.value) == (f"unknown config key {section}.{typo(key)} ({DEFAULT} via --set);"
                               f" did you mean {section}.{key}?")


@pytest.mark.parametrize(("section", "key"), DEFAULT_SECTIONS,
                         ids=[s for s, _ in DEFAULT_SECTIONS])
def test_a_typo_in_a_key_of_the_file_names_file_key_and_suggestion(tmp_path, section, key,
                                                                  capsys):
    text = DEFAULT.read_text()
    head = text.index(f"\n[{section}]\n")
    line = re.compile(rf"^{re.escape(key)}\s*=", re.M).search(text, head)
    assert line is not None
    bad = tmp_path / "typo.toml"
    bad.write_text(text[:line.start()] + typo(key) + text[line.start() + len(key):])
    assert main([str(bad)]) == EXIT_BAD_CONFIG
    err = capsys.readouterr().err.strip()
    assert err == (f"unknown config key {section}.{typo(key)} ({bad}); "
                   f"did you mean {section}.{key}?")


def test_an_unknown_section_names_the_nearest_section():
    cf = ConfigFile.load(DEFAULT).with_overrides(["pilots.altitude_m=1.0"])
    with pytest.raises(ConfigError) as info:
        check_keys(cf, SECTIONS)
    assert str(info.value) == (f"unknown config section [pilots] ({DEFAULT} via --set); "
                               "did you mean [pilot]?")


def test_an_unknown_controller_table_names_the_known_ones():
    cf = ConfigFile.load(DEFAULT).with_overrides(["controller.slvae.K_pt=1.0"])
    with pytest.raises(ConfigError, match=r"unknown config section \[controller.slvae\] "
                                          r".*did you mean \[controller.slave\]\?"):
        check_keys(cf, SECTIONS)


def test_a_key_far_from_every_valid_one_lists_the_valid_keys():
    cf = ConfigFile.load(DEFAULT).with_overrides(["recorder.zzz=1"])
    with pytest.raises(ConfigError, match=r"unknown config key recorder.zzz .*; \[recorder\] "
                                          r"has rate_hz$"):
        check_keys(cf, SECTIONS)


def test_each_process_checks_the_sections_of_its_own_side():
    """The slave does not import the master's readers (they meet only on the wire), so
    a typo in [ui] is the master's to reject; section names are checked by both."""
    cf = ConfigFile.load(DEFAULT).with_overrides(["ui.prot=1"])
    check_keys(cf, SLAVE_SECTIONS)
    with pytest.raises(ConfigError, match=r"did you mean ui\.port\?"):
        check_keys(cf, MASTER_SECTIONS)


@pytest.mark.parametrize(("override", "says"), [
    ("master.command_repeats=0", "config key master.command_repeats must be >= 1, got 0"),
    ("slave.rate_hz=-5", "config key slave.rate_hz must be > 0, got -5"),
    ("pilot.max_tilt_deg=70", "config key pilot.max_tilt_deg must be <= 60, got 70"),
    ("ui.port=70000", "config key ui.port must be < 65536, got 70000"),
    ('impair.both="loss 150%"', "config section [impair]: impairment 'loss 150%'"),
    ("virtual.sim_rate_hz=0", "config key virtual.sim_rate_hz must be > 0, got 0"),
    ("recorder.rate_hz=0", "config key recorder.rate_hz must be > 0, got 0"),
    ("joystick.rumble_full_m=0.1", "config key joystick.rumble_full_m must be > "
                                   "rumble_threshold_m"),
    ("bilateral.kp_xz=0", "config key bilateral.kp_xz must be > 0, got 0"),
    ("control.lead=1", "config key control.lead must be one of auto, on, off; got 1"),
    ("envelope.tilt_max_deg=95", "config key envelope.tilt_max_deg must be < 90, got 95"),
    ('fleet.vehicles=["a", "a"]', "config key fleet.vehicles has a repeated id"),
    ("master.predictive_display=1", "config key master.predictive_display must be true or "
                                    "false, got 1"),
])
def test_check_validates_the_values_of_every_section(override, says):
    cf = ConfigFile.load(DEFAULT).with_overrides([override])
    with pytest.raises(ConfigError) as info:
        check_config(cf, SECTIONS)
    assert says in str(info.value)


def test_the_registry_names_every_section_the_default_file_has():
    assert {s for s, _ in DEFAULT_SECTIONS} <= set(SECTIONS)


def _hold_udp(port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    return s


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow  # python -m master / slave in a child process
@pytest.mark.parametrize("process", ["master", "slave"])
def test_the_process_exits_2_on_a_set_typo_before_opening_a_socket(process):
    """Both ports are held by the test: a process that got past the config would fail
    to bind with a different message."""
    ports = [_free_udp_port(), _free_udp_port()]
    held = [_hold_udp(p) for p in ports]
    try:
        proc = subprocess.run(
            [sys.executable, "-m", process, "--duration", "1",
             "--set", f"link.master_port={ports[0]}", "--set", f"link.slave_port={ports[1]}",
             "--set", "link.slave_prot=1"],
            cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin",
                           "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"},
            capture_output=True, text=True, timeout=60)
    finally:
        for s in held:
            s.close()
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert lines == [f"{process}: unknown config key link.slave_prot "
                     f"({ROOT / 'configs' / 'default.toml'} via --set); "
                     "did you mean link.slave_port?"]
