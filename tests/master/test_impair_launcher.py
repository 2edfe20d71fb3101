"""master/impair.py, the master's one lab launcher: bad input is a ConfigError (one line,
exit 2 in ``python -m master``) raised before any socket opens; a good string starts the
relay on 127.0.0.1 between the master's and the slave's ports."""

from __future__ import annotations

import socket
from dataclasses import replace

import pytest

from common.config import ConfigError
from common.link import LinkConfig
from master.impair import start_relay


def _free_udp_ports(n: int) -> list[int]:
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


@pytest.mark.parametrize(("lcfg", "kw", "says"), [
    (LinkConfig(), {"impair": "delay 100"}, "needs a unit"),
    (LinkConfig(), {"impair": "loss 120%"}, "loss must be in [0, 100] %"),
    (LinkConfig(), {"schedule": "delay 50ms"}, "TIME: IMPAIRMENT"),
    (replace(LinkConfig(), transport="zenoh"), {"impair": "delay 50ms"}, "UDP transport"),
])
def test_bad_impairment_or_transport_is_a_config_error(lcfg: LinkConfig, kw: dict,
                                                       says: str) -> None:
    args = {"impair": None, "impair_up": None, "impair_down": None, "schedule": None, **kw}
    with pytest.raises(ConfigError) as exc:
        start_relay(lcfg, seed=0, record_applied=False, **args)
    assert says in str(exc.value)


def test_good_string_starts_the_relay_between_the_two_ports() -> None:
    m, s = _free_udp_ports(2)
    lcfg = replace(LinkConfig(), master_port=m, slave_port=s)
    relay = start_relay(lcfg, impair="delay 5ms", impair_up=None, impair_down=None,
                        schedule=None, seed=1, record_applied=False)
    try:
        assert relay.running
        assert {relay.ports.master_sends_to, relay.ports.slave_sends_to}.isdisjoint({m, s})
        assert str(relay.impairment.up) == "delay 5ms"
    finally:
        relay.stop()
    assert not relay.running
