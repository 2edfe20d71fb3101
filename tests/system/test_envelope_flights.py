"""Aggressive beginner pilots on the real processes (design §8): the real drone never leaves
the box by more than 0.1 m, never tilts beyond the envelope's limit + 10°, never touches
the floor while flying, and no failsafe fires.

The joystick path end to end: SDL's virtual joystick in a real ``python -m master
--pilot joystick --spawn-slave --headless`` process, the seeded beginner of
:mod:`common.sim.beginner` slamming all four sticks for ``QUADTELE_ENVELOPE_FLY_S`` (60 s)
after arm and take-off, then sticks centred and Land (``BEGINNER_DRIVER`` in the
harness). Four flights: UDP and Zenoh, each on a clean loopback link and with
``delay 250ms 50ms`` (UDP: the master's ``--impair`` relay; Zenoh, whose link is TCP:
:class:`tests.support.processes.TcpDelayProxy` in front of the slave's listener). The UDP
and the Zenoh flight of one link kind fly at the same time, so the two tests take
about 77 s each (QUADTELE_ENVELOPE_SERIAL=1 flies them one after the other).

What is checked comes from two independent places: the master's flight record
(``--record``, channel ``/real/state`` at 100 Hz, the slave's own reports) and the
summaries (master, and the slave's in its ``"slave"`` sub-dict). The figures of each
flight are printed (``pytest -s``) and written to ``<tmp>/<flight>/figures.json``.
"""

from __future__ import annotations

import json
import socket
from pathlib import Path

import pytest

from common.config import ConfigFile
from tests.support.envelope_flights import Flight, check_obstacles, fly, world_sets
from tests.support.processes import CONFIG, TcpDelayProxy, free_port

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("delayed", [False, True], ids=["clean", "delay250ms"])
def test_beginner_pilots_stay_inside_the_envelope_on_udp_and_zenoh(tmp_path: Path,
                                                                   delayed: bool) -> None:
    base = 20 if delayed else 10
    if not delayed:
        fly(tmp_path, [Flight("udp-clean", "udp", False, base + 1, tmp_path),
                       Flight("zenoh-clean", "zenoh", False, base + 2, tmp_path)])
        return
    # the delayed pair flies in rooms the master does not know, the slave with its sensor
    # and its avoidance (tests/system/test_obstacle_flights.py; all eight combinations
    # and the control without avoidance: make avoidance-flights)
    flights = [Flight("udp-delay-pillars", "udp", True, base + 1, tmp_path,
                      sets=world_sets("pillars")),
               Flight("zenoh-delay-warehouse", "zenoh", True, base + 2, tmp_path,
                      sets=world_sets("warehouse"))]
    fly(tmp_path, flights)
    for f in flights:
        fig = json.loads((f.dir / "figures.json").read_text())
        check_obstacles(fig, f"{f.name}: {json.dumps(fig, default=str)}")


def test_joystick_axis_values_invert_the_master_mapping() -> None:
    """The driver's axes come back through map_sticks as the beginner's sticks."""
    from master.pilots.joystick import JoystickConfig, JoystickReading, map_sticks
    from tests.support.processes import joystick_axis_values

    jc = JoystickConfig.from_section(ConfigFile.load(CONFIG).section("joystick"))
    for sticks in [(1, -1, 0, 1), (-1, 1, 1, -1), (0, 0, -1, 0), (0.5, -0.25, 0.0, 0.75)]:
        ax = joystick_axis_values(sticks, jc.axes, jc.invert, jc.dead_zone)
        axes = [0.0] * 6
        for a, v in ax.items():
            axes[a] = v / 32767
        got = map_sticks(JoystickReading(tuple(axes), ()), jc)
        assert got.as_tuple() == pytest.approx(sticks, abs=1e-4)


def test_tcp_delay_proxy_delays_both_ways_and_keeps_the_byte_order() -> None:
    """The Zenoh flights' delay: every chunk waits at least delay − jitter each way,
    and the stream arrives whole and in order (a byte stream cannot reorder)."""
    import threading
    import time

    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    target = srv.getsockname()[1]

    def echo() -> None:
        c, _ = srv.accept()
        with c:
            while data := c.recv(4096):
                c.sendall(data)

    threading.Thread(target=echo, daemon=True).start()
    port = free_port(socket.SOCK_STREAM)
    with TcpDelayProxy(port, target, "delay 40ms 10ms", seed=1) as proxy:
        cl = socket.create_connection(("127.0.0.1", port))
        cl.settimeout(5.0)
        got, rtts = b"", []
        for i in range(20):
            t0 = time.monotonic()
            cl.sendall(f"{i:03d};".encode())
            while len(got) < 4 * (i + 1):
                got += cl.recv(4096)
            rtts.append(time.monotonic() - t0)
        cl.close()
        stats = proxy.stats()
    srv.close()
    assert got == b"".join(f"{i:03d};".encode() for i in range(20))
    assert min(rtts) >= 2 * 0.030
    assert stats["up"]["chunks"] == 20 and stats["down"]["chunks"] == 20
    assert 30.0 <= stats["up"]["delay_ms_p50"] <= 60.0
    with pytest.raises(ValueError, match="delay and jitter only"):
        TcpDelayProxy(port, target, "delay 40ms loss 1%")
