"""The Betaflight backend's start-up refusals, without a firmware: one line, exit 2."""

from __future__ import annotations

import pytest

import slave.__main__ as slave_main
from slave.betaflight import netns


def test_without_root_the_backend_refuses_in_one_line(monkeypatch: pytest.MonkeyPatch,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    monkeypatch.setattr(netns.os, "geteuid", lambda: 1000)
    assert slave_main.main(["--backend", "betaflight-sitl", "--duration", "0.1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    assert "needs root" in err and "network namespace" in err and "--backend emulated" in err


def test_a_bad_backend_names_the_key_and_the_choices(capsys: pytest.CaptureFixture[str]
                                                     ) -> None:
    assert slave_main.main(["--set", 'slave.vehicle_backend="px4"', "--duration", "0.1"]) == 2
    err = capsys.readouterr().err
    assert "slave.vehicle_backend" in err and "betaflight-sitl" in err and "emulated" in err


def test_the_backend_written_under_the_kernels_key_points_to_its_own_key(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert slave_main.main(["--set", 'slave.backend="betaflight-sitl"', "--duration", "0.1"]) == 2
    err = capsys.readouterr().err
    assert "slave.backend" in err and 'slave.vehicle_backend = "betaflight-sitl"' in err


def test_emulated_stays_the_default() -> None:
    args = slave_main.parse_args([])
    *_, scfg, _lcfg, _ground, bcfg = slave_main.configure(args)
    assert scfg.vehicle_backend == "emulated" and bcfg is None


def test_a_start_that_could_not_bind_its_port_is_told_at_once_and_its_cli_session_retried(
        tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    """make test once saw "bind port 5761 for UART1 failed!!" on a first start in a fresh
    namespace: such a start never serves MSP. The wait for its port says so from its log
    at once (not after the 5 s timeout), only for this start's part of the log, and a CLI
    session on it returns None, so that configure() starts the firmware again."""
    import time

    from slave.betaflight.sitl import Sitl, SitlBindError

    sitl = object.__new__(Sitl)  # no firmware, no namespace: only the log is read
    sitl.run_dir, sitl._log_offset = tmp_path, 0
    log = tmp_path / "sitl.log"
    log.write_bytes(b"[system]Init...\nbind port 5761 for UART1 failed!!\n")
    t0 = time.monotonic()
    with pytest.raises(SitlBindError, match="could not bind its TCP port 5761"):
        sitl.connect_msp(timeout_s=5.0)
    assert time.monotonic() - t0 < 1.0
    assert sitl._cli_session(["set x = 1"], lambda: None) is None
    # the next start's part of the log only: a bound port there is what counts
    sitl._log_offset = log.stat().st_size
    with log.open("ab") as fh:
        fh.write(b"[system]Init...\nbind port 5761 for UART1\n")
    assert sitl._listening()
