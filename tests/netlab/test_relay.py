"""The user-space impairment relay with real UDP sockets on 127.0.0.1.

The stand-ins, the relay between them and the timing tests (:func:`timed`: SCHED_FIFO
threads, skipped where SCHED_FIFO is refused) are :mod:`tests.support.relay_probe`. The
tests that start the relay as its own process (the CLI, :class:`RelayProcess`) are slow.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from lab.netlab.impairment import Impairment, ImpairmentEngine, simulate
from lab.netlab.relay import Relay, RelayProcess
from tests.support.relay_probe import (
    HDR,
    LOOP,
    Endpoint,
    drain,
    link,
    loopback_socket,
    send_up,
    timed,
)


def expected(spec: str, n: int, seed: int, direction: int = 0, size: int = 32):
    """What the pure engine decides for n datagrams (the relay must do the same: its
    decisions depend on the arrival order only, except outages and rate)."""
    deps, counts = simulate(Impairment.parse(spec), [(0.0, bytes(size))] * n,
                            seed=2 * seed + direction)
    return deps, counts


def lateness_ms(relay: Relay, receiver: Endpoint, spec: str, n: int, seed: int,
                direction: int = 0) -> np.ndarray:
    """Per datagram, what the relay added beyond the engine's own delay for it (ms).

    The relay's record of each datagram (arrival and departure, in departure order, as
    the receiver got them on loopback) against the pure engine's delay for the same
    sequence number: the difference is the relay's lateness (plus one ``sendto``), never
    negative. Needs ``record_applied=True``; for impairments whose delays do not depend
    on arrival times (no ``rate``, no ``outage``)."""
    deps, _ = expected(spec, n, seed, direction)
    model = {d.index: d.delay_s * 1e3 for d in deps if not d.duplicate}
    applied = relay.applied()["up" if direction == 0 else "down"]
    assert len(applied) == len(receiver.got) == len(model)
    return np.array([(dep - arr) / 1e6 - model[HDR.unpack_from(data)[0]]
                     for (arr, dep, _), (_, data, _) in zip(applied, receiver.got,
                                                            strict=True)])


def test_passthrough_both_directions_and_reply_to_source():
    with link() as (master, slave, relay):
        master.send(relay.ports.master_sends_to, 1)
        slave.wait_for(1, 5.0)
        assert slave.seqs() == [1]
        # it came from the relay's slave-side port: replying to the source reaches the master
        _, _, src = slave.got[0]
        assert src == (LOOP, relay.ports.slave_sends_to)
        slave.send(src[1], 2)
        master.wait_for(1, 5.0)
        assert master.seqs() == [2]
        st = relay.stats()
        assert (st.up.received, st.up.sent, st.down.received, st.down.sent) == (1, 1, 1, 1)


@timed
def test_added_delay_is_close_to_requested():
    with link(impair="delay 20ms", priority="realtime",
              record_applied=True) as (master, slave, relay):
        send_up(master, relay, 100, 0.003)
        st = drain(relay, slave, 100)
        d = slave.one_way_ms()
        late = lateness_ms(relay, slave, "delay 20ms", 100, seed=0)
        assert len(d) == 100 and d.min() >= 20.0
        assert late.min() >= -1e-3  # never early (1 µs: due times are rounded to ns)
        # end to end adds two loopback hops and this process's threads (one GIL)
        assert np.median(d) < 20.6, d
        assert st.delay_p50_ms == pytest.approx(20.0, abs=0.3)
        assert st.late_p50_ms < 0.2


@timed
def test_jitter_std_close_to_requested():
    spec = "delay 30ms 8ms distribution normal"
    with link(impair=spec, seed=3, priority="realtime",
              record_applied=True) as (master, slave, relay):
        send_up(master, relay, 300, 0.002)
        st = drain(relay, slave, 300)
        d = slave.one_way_ms()
        # each datagram got the engine's own draw, plus the relay's lateness only
        late = lateness_ms(relay, slave, spec, 300, seed=3)
        assert late.min() >= -1e-3 and np.median(late) < 0.2
        assert np.median(d) == pytest.approx(30.0, abs=1.5), (
            f"end to end p50 {np.median(d):.3f} ms (the relay's lateness p50 "
            f"{np.median(late):.3f} ms, its delays p50 {st.delay_p50_ms:.3f} ms)")
        q25, q75 = np.percentile(d, [25, 75])
        assert (q75 - q25) / 1.349 == pytest.approx(8.0, rel=0.2)  # robust std
        assert st.delay_p50_ms == pytest.approx(np.median(d), abs=0.5)


def test_loss_is_exactly_the_engines():
    n, seed = 2000, 1
    with link(impair="loss 20%", seed=seed) as (master, slave, relay):
        send_up(master, relay, n, 0.0002)
        st = drain(relay, slave, n)
        deps, c = expected("loss 20%", n, seed)
        assert sorted(slave.seqs()) == [d.index for d in deps]
        assert st.lost == c.lost and st.sent == n - c.lost
        assert c.lost / n == pytest.approx(0.20, abs=0.03)


def test_duplicates_are_exactly_the_engines():
    n, seed = 1000, 2
    with link(impair="duplicate 20%", seed=seed) as (master, slave, relay):
        send_up(master, relay, n, 0.0003)
        st = drain(relay, slave, n)
        _, c = expected("duplicate 20%", n, seed)
        seqs = slave.seqs()
        assert set(seqs) == set(range(n))
        assert len(seqs) - n == st.duplicated == c.duplicated
        assert c.duplicated / n == pytest.approx(0.20, abs=0.04)


@timed
def test_reorder_sends_some_early():
    n, seed, spec = 300, 4, "delay 15ms reorder 25%"
    with link(impair=spec, seed=seed, priority="realtime",
              record_applied=True) as (master, slave, relay):
        send_up(master, relay, n, 0.001)
        st = drain(relay, slave, n)
        deps, c = expected(spec, n, seed)
        late = lateness_ms(relay, slave, spec, n, seed)
        assert late.min() >= -1e-3 and np.median(late) < 0.2
        seqs = slave.seqs()
        assert sorted(seqs) == list(range(n))
        assert seqs != sorted(seqs)
        assert st.reordered == c.reordered
        assert c.reordered / n == pytest.approx(0.25, abs=0.07)
        early = {d.index for d in deps if d.reordered}
        d = dict(zip(seqs, slave.one_way_ms(), strict=True))
        assert np.median([d[k] for k in early]) < 5.0
        assert min(d[k] for k in range(n) if k not in early) >= 15.0


def test_corruption_flips_exactly_the_engines_bits():
    n, seed, spec = 400, 5, "corrupt 30%"
    with link(impair=spec, seed=seed) as (master, slave, relay):
        payloads = [k.to_bytes(4, "big") * 8 for k in range(n)]
        for p in payloads:
            master.sock.sendto(p, (LOOP, relay.ports.master_sends_to))
            time.sleep(0.0002)
        st = drain(relay, slave, n)
        eng = ImpairmentEngine(Impairment.parse(spec), 2 * seed)
        want = [dep.data for p in payloads for dep in eng.submit(0.0, p)]
        got = [data for _, data, _ in slave.got]
        assert sorted(got) == sorted(want)
        flips = [bin(int.from_bytes(a, "big") ^ int.from_bytes(b, "big")).count("1")
                 for a, b in zip(payloads, want, strict=True)]
        assert set(flips) <= {0, 1}
        assert sum(flips) == st.corrupted == eng.counts.corrupted
        assert st.corrupted / n == pytest.approx(0.30, abs=0.07)


@timed
def test_outage_window_drops_everything_in_it():
    with link(impair="outage 300ms 300ms", priority="realtime",
              record_applied=True) as (master, slave, relay):
        sent: list[tuple[int, float]] = []
        k = 0
        while relay.elapsed_s() < 0.9:
            sent.append((k, relay.elapsed_s()))
            master.send(relay.ports.master_sends_to, k)
            k += 1
            time.sleep(0.005)
        st = drain(relay, slave, len(sent))
        got = set(slave.seqs())
        # the relay's decision, exactly: nothing that reached it inside the window left
        arrived = [(a - relay.origin_ns) / 1e9 for a, _, _ in relay.applied()["up"]]
        assert len(arrived) == len(got) == len(sent) - st.outage
        assert not [t for t in arrived if 0.3 <= t < 0.6]
        # the sender's clock: its stamp and the relay's arrival are µs apart (SCHED_FIFO)
        for seq, t in sent:
            if 0.31 <= t < 0.59:
                assert seq not in got, (seq, t)
            elif t < 0.29 or t >= 0.61:
                assert seq in got, (seq, t)
        inside = sum(1 for _, t in sent if 0.3 <= t < 0.6)
        assert abs(st.outage - inside) <= 2 and st.outage > 0


def test_directions_have_their_own_impairment():
    with link(impair_up="delay 30ms", impair_down="") as (master, slave, relay):
        master.send(relay.ports.master_sends_to, 1)
        slave.send(relay.ports.slave_sends_to, 2)
        master.wait_for(1, 5.0)
        slave.wait_for(1, 5.0)
        assert slave.one_way_ms()[0] >= 30.0
        st = relay.stats()
        # the down direction lacks the 30 ms (not "< 5 ms": under make test-fast's load
        # a normal-priority relay's wake-up once put its p50 above that)
        assert st.up.delay_p50_ms >= 30.0
        assert st.down.delay_p50_ms < st.up.delay_p50_ms - 20.0, (st.down, st.up)


@timed
def test_rate_limit_spaces_packets():
    with link(impair="rate 1mbit", priority="realtime") as (master, slave, relay):
        for k in range(20):
            master.send(relay.ports.master_sends_to, k, size=1000)
        drain(relay, slave, 20)
        t = np.array([g[0] for g in slave.got]) / 1e6
        tx_ms = (1000 + 42) * 8 / 1e6 * 1e3
        assert np.median(np.diff(t)) == pytest.approx(tx_ms, rel=0.15)
        assert t[-1] - t[0] == pytest.approx(19 * tx_ms, rel=0.1)


def test_queue_is_bounded():
    with link(impair="delay 300ms limit 10") as (master, slave, relay):
        for k in range(50):
            master.send(relay.ports.master_sends_to, k)
        end = time.monotonic() + 5.0
        while relay.stats().up.received < 50 and time.monotonic() < end:
            time.sleep(0.005)
        assert relay.stats().up.queued <= 10
        st = drain(relay, slave, 50)
        assert len(slave.got) == 10
        assert st.overflow == 40 and st.queued == 0


def test_byte_bound():
    with link(impair="delay 300ms", max_queue_bytes=10_000) as (master, slave, relay):
        for k in range(20):
            master.send(relay.ports.master_sends_to, k, size=1000)
        st = drain(relay, slave, 20)
        assert len(slave.got) == 10
        assert st.overflow == 10


def test_stop_is_prompt_and_idempotent():
    with link(impair="delay 5s") as (master, _, relay):
        master.send(relay.ports.master_sends_to, 1)
        assert relay.running
        t = time.monotonic()
        relay.stop()
        relay.stop()
        assert not relay.running
        assert time.monotonic() - t < 1.0


def test_bad_ports_and_strings_are_clear_errors():
    with pytest.raises(ValueError, match="to_master and to_slave ports must be given"):
        Relay(listen_master=0, listen_slave=0, to_master=0, to_slave=5)
    with pytest.raises(ValueError, match=r"impairment 'loss 150%': loss must be in"):
        Relay(listen_master=0, listen_slave=0, to_master=5, to_slave=6, impair="loss 150%")
    busy = loopback_socket()
    try:
        with pytest.raises(OSError, match="relay cannot bind"):
            Relay(listen_master=busy.getsockname()[1], listen_slave=0, to_master=5, to_slave=6)
    finally:
        busy.close()


@pytest.mark.slow  # python -m lab.netlab.relay in a child process
def test_cli_subprocess_ready_forward_and_final_stats():
    master, slave = Endpoint(), Endpoint()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "lab.netlab.relay", "--listen-master", "0", "--listen-slave",
         "0", "--to-master", str(master.port), "--to-slave", str(slave.port),
         "--impair", "delay 10ms", "--seed", "3", "--json", "--duration", "20"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        ready = json.loads(proc.stdout.readline())
        assert ready["event"] == "ready" and ready["up"] == "delay 10ms"
        master.send(ready["master_sends_to"], 7)
        slave.wait_for(1, 5.0)
        assert slave.seqs() == [7]
        assert slave.one_way_ms()[0] >= 10.0
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=5)
        final = json.loads(out.strip().splitlines()[-1])
        assert final["event"] == "final" and final["up"]["sent"] == 1
        assert proc.returncode == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        master.close()
        slave.close()


@pytest.mark.slow  # python -m lab.netlab.relay in a child process
def test_cli_rejects_bad_impairment():
    res = subprocess.run(
        [sys.executable, "-m", "lab.netlab.relay", "--listen-master", "0", "--listen-slave",
         "0", "--to-master", "5", "--to-slave", "6", "--impair", "loss 150%"],
        capture_output=True, text=True, timeout=20)
    assert res.returncode == 2
    assert res.stderr.strip() == ("relay: argument --impair: impairment 'loss 150%': loss "
                                  "must be in [0, 100] %, got 150% "
                                  "(python -m lab.netlab.relay --help)")


@pytest.mark.slow  # RelayProcess: the relay in a child process
@timed
def test_relay_process_forwards_and_reports():
    master, slave = Endpoint(), Endpoint()
    try:
        with RelayProcess.between(master.port, slave.port, impair_up="delay 20ms",
                                  impair_down="loss 100%", seed=1, stats_every=0.2) as relay:
            for k in range(20):
                master.send(relay.ports.master_sends_to, k)
                slave.send(relay.ports.slave_sends_to, k)
                time.sleep(0.002)
            slave.wait_for(20, 3.0)
            d = slave.one_way_ms()
            assert len(d) == 20 and np.median(d) == pytest.approx(20.0, abs=1.5)
            assert str(relay.impairment.up) == "delay 20ms"
            final = relay.stop()
        assert final is not None
        assert final.up.sent == 20 and final.up.delay_p50_ms == pytest.approx(20.0, abs=0.5)
        assert final.down.received == 20 and final.down.lost == 20
        assert master.got == []
        assert not relay.running
    finally:
        master.close()
        slave.close()


def test_relay_process_bad_string_raises_before_start():
    with pytest.raises(ValueError, match="impairment 'loss 150%'"):
        RelayProcess.between(5, 6, impair="loss 150%")


def test_stats_json_round_trip_without_nan():
    from lab.netlab.relay import DirectionStats, RelayStats

    st = RelayStats(DirectionStats("up", received=3, delay_mean_ms=1.5), DirectionStats("down"),
                    2.0)
    text = json.dumps(st.to_dict(), allow_nan=False)
    back = RelayStats.from_dict(json.loads(text))
    assert back.up.received == 3 and back.up.delay_mean_ms == 1.5
    assert np.isnan(back.down.delay_mean_ms)


@pytest.mark.slow  # python -m lab.netlab.relay in a child process
def test_cli_reads_impair_section_of_a_config(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('[impair]\nboth = "delay 10ms"\ndown = "loss 5%"\nseed = 9\n')
    res = subprocess.run(
        [sys.executable, "-m", "lab.netlab.relay", "--listen-master", "0", "--listen-slave",
         "0", "--to-master", "5", "--to-slave", "6", "--config", str(cfg), "--json",
         "--duration", "0.2"], capture_output=True, text=True, timeout=20)
    assert res.returncode == 0, res.stderr
    ready = json.loads(res.stdout.splitlines()[0])
    assert (ready["up"], ready["down"], ready["seed"]) == ("delay 10ms", "loss random 5%", 9)


def test_relay_realtime_priority_is_the_common_sched_fifo_request(monkeypatch) -> None:
    """``--priority realtime`` asks through common.realtime (one SCHED_FIFO request)."""
    from lab.netlab.relay import engine

    calls: list[int] = []
    monkeypatch.setattr(os, "sched_setscheduler", lambda pid, pol, prm: calls.append(pol))
    assert engine._raise_priority("realtime") == "realtime"
    assert calls and calls[0] & os.SCHED_FIFO

    def refuse(*_: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    assert engine._raise_priority("realtime") == "normal"
