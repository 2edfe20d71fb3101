"""Link robustness (design §6), cases (e), (f), (g): corrupted, forged, replayed and
flooded datagrams.

(e)+(f) share one HMAC-keyed flight through our own chain (slave ← relay ← capture tee
← master): the relay corrupts 5 % of the datagrams each way, and mid-flight the test
sends forged datagrams (wrong key, no tag: a keyless ``body || crc``) to both ends and
replays genuine master datagrams the tee captured. The relay is stopped before the two
ends, so every datagram it delivered has been counted when they write their summaries,
and the reject counts can be checked exactly.

(e') is the same corruption without a key: the CRC-32 trailer catches every flipped bit
("bad_checksum"), with the same exact accounting.

(g), the flood of both ports of a hovering pair, is now the structure-aware fuzz flight
of test_fuzz_live.py (the flooder's random and byte-mutated datagrams are one of its
families).

(e)+(f) and (e') are independent and fly at the same time (one module fixture,
:mod:`tests.support.pairs`).
"""

from __future__ import annotations

import secrets
import time

import msgpack
import pytest

from common.link import Command, Header, Message, Mode, Reference, StateReport, encode
from common.link.codec import TAG_BYTES
from common.maths.quaternion import IDENTITY
from tests.support.pairs import fly_two_at_a_time
from tests.support.robustness import flight_row, fly_chain, record_row, with_own_procs

pytestmark = pytest.mark.slow

N_FORGED = 150      # per kind (wrong key, no tag) and per end
N_REPLAY_OLD = 150  # the first datagrams of the flight (far outside the replay window)
N_REPLAY_NEW = 40   # captured 0.2-0.6 s before the replay (inside the 64-wide window)


def _send_all(port: int, datagrams: list[bytes], gap_s: float = 0.0005) -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for d in datagrams:
            s.sendto(d, ("127.0.0.1", port))
            time.sleep(gap_s)


def _attack(ctx: dict, out: dict) -> None:
    """Mid-flight: forged datagrams to both ends, replays of genuine ones to the slave."""
    ctx["slave"].wait_for(r"takeoff -> flying", 30)
    time.sleep(1.0)
    tee = ctx["tee"]
    with tee.lock:
        last = tee.recent[-1]
    genuine = msgpack.unpackb(last[:-TAG_BYTES], raw=False)
    session, seq = genuine["ss"], genuine["n"]
    wrong_key = secrets.token_bytes(32)
    now = time.monotonic_ns()
    # forged references in the master's own session, ahead of its sequence, commanding
    # a landing: accepted, they would land the drone and make the master's packets stale
    forged_refs = [Message(Header("master", session, seq + 1000 + i, now, 0, 0, 0),
                           Reference((3.0, 2.0, 3.0), (0, 0, 0), IDENTITY, IDENTITY,
                                     Command.LAND, 10_000 + i, "intruder"))
                   for i in range(2 * N_FORGED)]
    forged_states = [Message(Header("slave", 0x5EED + i, 1 + i, now, 0, 0, 0),
                             StateReport((0, 0, 0), (0, 0, 0), IDENTITY, (0, 0, 0),
                                         (0, 0, 0, 0), Mode.IDLE, "ok", False))
                     for i in range(2 * N_FORGED)]
    to_slave = [encode(m, wrong_key) for m in forged_refs[:N_FORGED]] + \
        [encode(m, None) for m in forged_refs[N_FORGED:]]
    to_master = [encode(m, wrong_key) for m in forged_states[:N_FORGED]] + \
        [encode(m, None) for m in forged_states[N_FORGED:]]
    _send_all(ctx["slave_port"], to_slave)
    _send_all(ctx["master_port"], to_master)
    with tee.lock:
        old = list(tee.first[:N_REPLAY_OLD])
        recent = list(tee.recent)
    # the newest 20 (0.2 s) are left out: one of them may not have reached the slave yet
    new = recent[-(N_REPLAY_NEW + 20):-20]
    _send_all(ctx["slave_port"], new + old, gap_s=0.0002)
    out.update(forged_to_slave=len(to_slave), forged_to_master=len(to_master),
               replayed_old=len(old), replayed_recent=len(new), attack_seq=seq)


CORRUPT = "corrupt 5%"


def _fly_attacked(procs, tmp_path):
    """(e)+(f): the keyed chain with the tee, attacked mid-flight; (flight, attack)."""
    key = secrets.token_hex(32).encode()
    attack: dict = {}
    f = fly_chain(procs, tmp_path, impair_up=CORRUPT, impair_down=CORRUPT, seed=31, key=key,
                  tee=True, during=lambda ctx: _attack(ctx, attack))
    return f, attack


def test_corrupted_forged_and_replayed_datagrams_all_rejected_flight_unaffected(flights,
                                                                               request):
    impair = CORRUPT
    f, attack = flights.take(request.node.name)
    s, sl, r = f.summary, f.slave, f.relay
    up, down = r["up"], r["down"]
    rs, rm = sl["rejected_by_reason"], s["rejected_by_reason"]
    n_replay = attack["replayed_old"] + attack["replayed_recent"]
    print(f"\n(e)+(f) HMAC on, {impair} each way: relay corrupted up {up['corrupted']} of "
          f"{up['sent']}, down {down['corrupted']} of {down['sent']}; forged "
          f"{attack['forged_to_slave']} to the slave and {attack['forged_to_master']} to the "
          f"master, replayed {attack['replayed_old']} old + {attack['replayed_recent']} recent "
          f"genuine references; slave rejected {rs}, master rejected {rm}; RMS "
          f"{s['rms_position_error_m']} m max {s['max_position_error_m']} m; failsafes "
          f"{sl['failsafe_events']}")
    assert s["authenticated"] and sl["link"]["authenticated"]
    assert len(attack) == 5 and attack["replayed_old"] == N_REPLAY_OLD
    assert attack["replayed_recent"] == N_REPLAY_NEW
    # (e) every corrupted datagram the relay delivered was rejected, as bad_mac
    #     (at most ``queued`` corrupted ones were still in the relay when it stopped)
    assert up["corrupted"] > 0 and down["corrupted"] > 0
    bad_s = rs.get("bad_mac", 0) - attack["forged_to_slave"] // 2
    bad_m = rm.get("bad_mac", 0) - attack["forged_to_master"] // 2
    assert up["corrupted"] - up["queued"] <= bad_s <= up["corrupted"], (rs, up)
    assert down["corrupted"] - down["queued"] <= bad_m <= down["corrupted"], (rm, down)
    # ...and everything else the relay delivered was accepted (nothing lost, nothing
    # extra), but the references sent before the master had heard the slave: with a key
    # those are not used, each counted as unconfirmed (PROTOCOL.md section 4)
    unconfirmed = rs.get("unconfirmed", 0)
    assert unconfirmed == sl["refs_unconfirmed"], (rs, sl["refs_unconfirmed"])
    assert sl["refs_accepted"] == up["sent"] - bad_s - unconfirmed, (sl["refs_accepted"], up)
    assert s["states_received"] == down["sent"] - bad_m, (s["states_received"], down)
    # (f) forged: wrong key -> bad_mac (counted above), no tag -> missing_mac
    assert rs.get("missing_mac") == attack["forged_to_slave"] // 2, rs
    assert rm.get("missing_mac") == attack["forged_to_master"] // 2, rm
    # (f) replayed genuine datagrams: too old for the window (stale) or seen (duplicate)
    assert rs.get("stale", 0) + rs.get("duplicate", 0) == n_replay, rs
    assert rs.get("duplicate", 0) > 0 and rs.get("stale", 0) >= N_REPLAY_OLD, rs
    assert sum(rs.values()) == sl["refs_rejected"] == \
        bad_s + attack["forged_to_slave"] + n_replay + unconfirmed
    assert set(rm) == {"bad_mac", "missing_mac"}, rm
    # the flight was not affected: the normal sequence of modes only (no forged LAND)
    causes = [t["cause"] for t in sl["transitions"]]
    assert causes == ["arm", "takeoff", "at_target", "land", "touchdown", "disarm"], causes
    assert sl["failsafe_events"] == {} and s["failsafe_events"] == 0
    assert s["mission_done"] and not sl["armed"]
    assert s["rms_position_error_m"] < 0.2, s["rms_position_error_m"]  # baseline ~0.1 m
    record_row(flight_row(
        "e_f_corrupt_forged_replayed", f"HMAC on; both: {impair}; + forged/replayed", f,
        corrupted_up=up["corrupted"], corrupted_down=down["corrupted"],
        forged_to_slave=attack["forged_to_slave"], forged_to_master=attack["forged_to_master"],
        replayed_to_slave=n_replay))


def test_corrupted_datagrams_without_a_key_all_rejected_by_the_crc(flights, request):
    """Without a key a flipped bit used to decode as a valid (wrong) reference more often
    than not; the CRC-32 trailer now rejects each one, and nothing else is lost."""
    impair = CORRUPT
    f = flights.take(request.node.name)
    s, sl, r = f.summary, f.slave, f.relay
    up, down = r["up"], r["down"]
    rs, rm = sl["rejected_by_reason"], s["rejected_by_reason"]
    print(f"\n(e') no key, {impair} each way: relay corrupted up {up['corrupted']} of "
          f"{up['sent']}, down {down['corrupted']} of {down['sent']}; slave rejected {rs}, "
          f"master rejected {rm}; RMS {s['rms_position_error_m']} m max "
          f"{s['max_position_error_m']} m; failsafes {sl['failsafe_events']}")
    assert not s["authenticated"] and not sl["link"]["authenticated"]
    assert up["corrupted"] > 0 and down["corrupted"] > 0
    # every corrupted datagram delivered was rejected, as bad_checksum and nothing else
    # (at most ``queued`` corrupted ones were still in the relay when it stopped)
    bad_s, bad_m = rs.get("bad_checksum", 0), rm.get("bad_checksum", 0)
    assert set(rs) <= {"bad_checksum"} and set(rm) <= {"bad_checksum"}, (rs, rm)
    assert up["corrupted"] - up["queued"] <= bad_s <= up["corrupted"], (rs, up)
    assert down["corrupted"] - down["queued"] <= bad_m <= down["corrupted"], (rm, down)
    # ...and everything else the relay delivered was accepted (nothing lost, nothing extra)
    assert sl["refs_accepted"] == up["sent"] - bad_s, (sl["refs_accepted"], up)
    assert s["states_received"] == down["sent"] - bad_m, (s["states_received"], down)
    assert sl["refs_rejected"] == bad_s
    causes = [t["cause"] for t in sl["transitions"]]
    assert causes == ["arm", "takeoff", "at_target", "land", "touchdown", "disarm"], causes
    assert sl["failsafe_events"] == {} and s["failsafe_events"] == 0
    assert s["mission_done"] and not sl["armed"]
    assert s["rms_position_error_m"] < 0.2, s["rms_position_error_m"]  # baseline ~0.1 m


@pytest.fixture(scope="module")
def flights(request, tmp_path_factory):
    """(e)+(f) and (e'), at the same time (separate chains, ports and directories)."""
    return fly_two_at_a_time(request, tmp_path_factory, {
        "test_corrupted_forged_and_replayed_datagrams_all_rejected_flight_unaffected":
            with_own_procs(_fly_attacked),
        "test_corrupted_datagrams_without_a_key_all_rejected_by_the_crc": with_own_procs(
            lambda procs, d: fly_chain(procs, d, impair_up=CORRUPT, impair_down=CORRUPT,
                                       seed=33)),
    })
