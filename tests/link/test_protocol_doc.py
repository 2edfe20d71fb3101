"""PROTOCOL.md matches the code: every field (with its type), every bound, command,
mode, failsafe token and rejection reason the code has is in the document, nothing the
code lacks is, and the worked example is byte for byte what the encoder sends."""

from __future__ import annotations

import re
import zlib
from pathlib import Path

import msgpack
import pytest

from common.link import codec, protocol
from common.link.codec import REASONS, encode
from common.link.protocol import Command, Header, Message, Mode, Reference
from slave import modes
from tests.support.link_factories import header, reference, state

DOC = (Path(__file__).resolve().parents[2] / "PROTOCOL.md").read_text()


def _section(title: str) -> str:
    m = re.search(rf"^#+ {re.escape(title)}\n(.*?)(?=^#+ )", DOC + "\n# end", re.M | re.S)
    assert m, f"PROTOCOL.md has no section {title!r}"
    return m.group(1)


def _rows(title: str) -> dict[str, list[str]]:
    """First-column key (in backticks) -> the other cells, for one section's table."""
    out = {}
    for line in _section(title).splitlines():
        m = re.match(r"\| `([^`]+)` \|(.*)\|\s*$", line)
        if m:
            out[m.group(1)] = [c.strip() for c in m.group(2).split(" | ")]
    return out


def _type_ok(doc_type: str, value: object) -> bool:
    m = re.fullmatch(r"float(\[3\])?\[(\d+)–(\d+)\]", doc_type)
    if m:  # a list of lo–hi floats (or of 3-float lists)
        inner = "float[3]" if m.group(1) else "float"
        return (type(value) is list and int(m.group(2)) <= len(value) <= int(m.group(3))
                and all(_type_ok(inner, v) for v in value))
    if doc_type.endswith(" or nil") and doc_type.startswith("float["):
        return value is None or _type_ok(doc_type.removesuffix(" or nil"), value)
    if doc_type.startswith("float["):
        n = int(doc_type[6:-1])
        return type(value) is list and len(value) == n and all(type(v) is float for v in value)
    return {
        "uint": lambda v: type(v) is int and v >= 0,
        "uint64": lambda v: type(v) is int and 0 <= v < 2**64,
        "uint32": lambda v: type(v) is int and 0 <= v < 2**32,
        "str": lambda v: type(v) is str,
        "bool": lambda v: type(v) is bool,
        "float": lambda v: type(v) is float,
        "float or nil": lambda v: v is None or type(v) is float,
        "uint or nil": lambda v: v is None or (type(v) is int and v >= 0),
        "map": lambda v: type(v) is dict,
        "map or nil": lambda v: v is None or type(v) is dict,
        "bin": lambda v: type(v) is bytes,
    }[doc_type](value)


SCAN_TITLE = "Scan payload (`t` = `scan`, slave → master, v4)"


def _scan_chunk() -> object:
    """A chunk of a real lidar16 scan, the first one (it carries the description)."""
    from tests.support.scan_factories import lidar_chunks

    return lidar_chunks()[0]


@pytest.mark.parametrize(("title", "payload"), [
    ("Reference payload (`t` = `ref`, master → slave)", reference()),
    ("State payload (`t` = `state`, slave → master)", state(ref_age_ms=3.5)),
    (SCAN_TITLE, None),
])
def test_every_field_is_documented_with_its_type(title: str, payload: object) -> None:
    payload = _scan_chunk() if payload is None else payload
    wire = msgpack.unpackb(encode(Message(header(), payload))[:-codec.CRC_BYTES])  # type: ignore[arg-type]
    env, p = _rows("Envelope (every type)"), _rows(title)
    assert set(env) == set(wire) == codec._HEADER_KEYS
    keys = (codec.REFERENCE_KEYS if isinstance(payload, Reference) else
            codec.STATE_KEYS if title.startswith("State") else codec.SCAN_KEYS)
    if keys is codec.SCAN_KEYS:  # the description's own table, every key with its type
        desc = {k: cells for k, cells in p.items() if k in codec.DESCRIPTION_KEYS}
        p = {k: cells for k, cells in p.items() if k not in codec.DESCRIPTION_KEYS}
        assert set(desc) == set(wire["p"]["d"]) == set(codec.DESCRIPTION_KEYS)
        for k, cells in desc.items():
            assert _type_ok(cells[1], wire["p"]["d"][k]), (k, cells[1], wire["p"]["d"][k])
    assert set(p) == set(wire["p"]) == set(keys)
    for k, cells in env.items():
        assert _type_ok(cells[1], wire[k]), (k, cells[1], wire[k])
    for k, cells in p.items():
        assert _type_ok(cells[1], wire["p"][k]), (k, cells[1], wire["p"][k])


def test_every_rejection_reason_and_no_other() -> None:
    documented = list(_rows("8. Rejection reasons"))
    assert sorted(documented) == sorted(REASONS) and len(set(documented)) == len(documented)


def test_commands_modes_and_failsafe_tokens_are_listed() -> None:
    ref, st = (_rows("Reference payload (`t` = `ref`, master → slave)"),
               _rows("State payload (`t` = `state`, slave → master)"))
    assert re.findall(r"`(\w+)`", ref["c"][-1]) == [c.value for c in Command]
    assert re.findall(r"`(\w+)`", st["md"][-1]) == [m.value for m in Mode]
    tokens = [v for k, v in vars(modes).items() if k in (
        "FAILSAFE_OK", "LINK_LOST_HOLD", "LINK_LOST_LAND", "LINK_LOST_DISARM", "MASTER_RESTART")]
    assert set(re.findall(r"`(\w+)`", st["fs"][-1])) == set(tokens)


def test_constants_in_the_text_are_the_codes() -> None:
    assert protocol.VERSION == 7 and "version 7" in DOC and "exactly 7 (`VERSION`)" in DOC
    assert f"at most **{protocol.MAX_DATAGRAM_BYTES} bytes**" in DOC
    assert codec.TAG_BYTES == 16 and codec.CRC_BYTES == 4 and codec.MIN_KEY_BYTES == 16
    assert "**first 16 bytes**" in DOC and "4 bytes\n  **big-endian**" in DOC
    assert protocol.UNIT_QUATERNION_TOL == 1e-3 and "within 1e-3" in DOC
    assert zlib.crc32(b"123456789") == 0xCBF43926 and "0xCBF43926" in DOC
    lim = codec._UNPACK_LIMITS
    assert (f"strings ≤ {lim['max_str_len']} bytes, arrays ≤ {lim['max_array_len']} items, "
            f"maps ≤ {lim['max_map_len']} entries,\n  `bin` ≤ {lim['max_bin_len']} bytes") in DOC
    assert lim["max_ext_len"] == 0 and "`ext` is refused by the parser" in DOC
    assert lim["max_array_len"] == protocol.MAX_CHANNELS
    ref = _rows("Reference payload (`t` = `ref`, master → slave)")
    st = _rows("State payload (`t` = `state`, slave → master)")
    assert f"≤ {protocol.MAX_POSITION_M:g}" in ref["x"][-1] == st["x"][-1]
    assert f"≤ {protocol.MAX_VELOCITY_M_S:g}" in ref["xd"][-1] == st["xd"][-1]
    assert f"≤ {protocol.MAX_BODY_RATE_RAD_S:g}" in st["w"][-1]
    assert f"≤ {protocol.MAX_ROTOR_SPEED_RAD_S:g}" in st["rw"][-1]
    assert f"0 … {protocol.MAX_LOOP_HZ:.0f}" in st["lh"][-1]
    for k in ("pe", "ra"):
        assert f"0 … {protocol.MAX_MS:.0f}" in st[k][-1]
    assert f"0 … {protocol.MAX_COMMAND_COUNTER}" in ref["cn"][-1]
    assert f"≤ {protocol.MAX_FORCE_N:g}" in ref["f"][-1]
    assert [f"`{c}`" in ref["cm"][-1] for c in protocol.CONTROLS] == [True] * 2
    assert all(f"`{c}`" in st["cm"][-1] for c in protocol.APPLIED_CONTROLS)
    assert f"≤ {protocol.MAX_PILOT_CHARS} printable" in ref["pl"][-1]
    assert "1–16 of `A-Z a-z 0-9 _ . -`" in DOC and protocol._SENDER.pattern == \
        r"[A-Za-z0-9_.\-]{1,16}"
    assert "1–24 of `A-Z a-z 0-9 _ . -`" in st["fs"][-1] and protocol._TOKEN.pattern == \
        r"[A-Za-z0-9_.\-]{1,24}"
    assert all(f"`{r.value}`" in st["cr"][-1] for r in protocol.CommandResult)


def test_every_command_result_reason_is_documented_in_section_6() -> None:
    sec = _section("Command results (v3)")
    for reason in (*protocol.REFUSAL_REASONS, *protocol.ABORT_REASONS):
        assert f"| `{reason}` |" in sec, reason
    documented = set(re.findall(r"^\| `([a-z_]+)` \| (?:refused|aborted)", sec, re.M))
    assert documented == set(protocol.REFUSAL_REASONS) | set(protocol.ABORT_REASONS)


def test_sequence_rules_in_the_text_are_the_filters() -> None:
    from common.link import sequence

    assert f"a {sequence.WINDOW}-wide window" in DOC
    assert f"The last {sequence.RETIRED_SESSIONS} replaced\n   sessions" in DOC


def _hex_block() -> bytes:
    m = re.search(r"## 9\. Worked example.*?```\n(.*?)```", DOC, re.S)
    assert m
    return bytes.fromhex("".join(m.group(1).split()))


def test_worked_example_is_what_the_encoder_sends() -> None:
    h = Header("master", 0x0123456789ABCDEF, 1, 5_000_000_000, 0, 0, 0)
    r = Reference((0.0, 1.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0),
                  (1.0, 0.0, 0.0, 0.0), Command.ARM, 1, "doc")
    plain = encode(Message(h, r))
    assert _hex_block() == plain and f"({len(plain)} bytes;" in DOC
    assert plain[-4:] == zlib.crc32(plain[:-4]).to_bytes(4, "big")
    keyed = encode(Message(h, r), b"0123456789abcdef")
    assert keyed[:-16] == plain[:-4]
    assert f"`{keyed[-16:].hex()}` ({len(keyed)} bytes)" in DOC
    assert codec.decode(plain).payload == r


def _extremes() -> dict[tuple[str, bool], tuple[int, int]]:
    """Smallest and largest encoded ``ref`` and ``state`` (trailer included), without
    and with a key, over the smallest and largest value of every field."""
    import itertools

    from common.link.protocol import StateReport

    key = b"k" * 32
    f = 0.123456789
    out: dict[tuple[str, bool], list[int]] = {}

    def head(sender: str, big: bool) -> Header:
        n = 1 << 40
        return Header(sender, (1 << 63) + 5 if big else 1, n if big else 1,
                      (1 << 62) if big else 0, (1 << 62) if big else 0, n if big else 0,
                      (1 << 63) + 7 if big else 0)

    for big, k, fu, cmd in itertools.product([False, True], [None, key],
                                             [None, (f, f, f)], [Command.NONE, Command.TAKEOFF]):
        ref = Reference((f, f, f), (f, f, f), (1, 0, 0, 0), (1, 0, 0, 0), cmd,
                        (1 << 31) if big else 0, pilot="joystick" if big else "hover",
                        control="ground" if fu else "onboard", F_u=fu)
        out.setdefault(("ref", k is not None), []).append(
            len(encode(Message(head("master", big), ref), k)))
    from common.link.protocol import ABORT_REASONS, REFUSAL_REASONS, CommandResult

    longest = max((*REFUSAL_REASONS, *ABORT_REASONS), key=len)
    results = [(CommandResult.NONE, ""), (CommandResult.DONE, ""),
               (CommandResult.ACCEPTED, ""), (CommandResult.REFUSED, longest)]
    for big, k, age, mode, fs, (cr, cw) in itertools.product(
            [False, True], [None, key], [None, 12.5], [Mode.IDLE, Mode.TAKEOFF],
            ["ok", "link_lost_land"], results):
        big_int = (1 << 31) if big else 0
        st = StateReport((f, f, f), (f, f, f), (1, 0, 0, 0), (f, f, f), (f, f, f, f), mode=mode,
                         failsafe=fs, armed=big, loop_hz=499.9 if big else 0.0,
                         period_error_p99_ms=f, overruns=big_int, ref_age_ms=age,
                         refs_accepted=big_int, refs_rejected=big_int, command_ack=big_int,
                         control="fallback" if big else "onboard", command_result=cr,
                         command_reason=cw, playout="timeline" if big else "off",
                         playout_ms=100 * f if big else None, late_fraction=f if big else 0.0,
                         extrapolated_fraction=f if big else 0.0)
        out.setdefault(("state", k is not None), []).append(
            len(encode(Message(head("slave", big), st), k)))
    return {kk: (min(v), max(v)) for kk, v in out.items()}


def test_the_sizes_in_the_text_are_what_the_encoder_sends() -> None:
    ext = _extremes()
    m = re.search(r"A `ref`\s+is (\d+)–(\d+) bytes and a `state` (\d+)–(\d+) bytes", DOC)
    assert m, "PROTOCOL.md section 1 gives no size range"
    ref_lo, ref_hi, st_lo, st_hi = (int(g) for g in m.groups())
    assert (ref_lo, ref_hi) == (ext[("ref", False)][0], ext[("ref", True)][1]), ext
    assert (st_lo, st_hi) == (ext[("state", False)][0], ext[("state", True)][1]), ext
    assert ext[("ref", True)][1] - ext[("ref", False)][1] == 12  # tag 16 B against CRC 4 B


def test_the_scan_bounds_in_the_text_are_the_codes() -> None:
    sc = _rows(SCAN_TITLE)
    assert protocol.RANGE_STEP_M == 1e-3 and "c × 1 mm (`RANGE_STEP_M`)" in sc["r"][-1]
    assert (protocol.RANGE_CODE_INVALID, protocol.RANGE_CODE_NO_RETURN) == (0, 65535)
    assert "0 invalid" in sc["r"][-1] and "65535 no return" in sc["r"][-1]
    assert f"≤ {protocol.MAX_SCAN_RANGE_M:g}" in sc["r1"][-1]
    assert f"0 < · ≤ {protocol.MAX_SCAN_RANGE_M:g}" in sc["rr"][-1]
    assert f"0 < · ≤ {protocol.MAX_SENSOR_RATE_HZ:g}" in sc["hz"][-1]
    assert f"0 … {protocol.MAX_NOISE_M:g}" in sc["ns"][-1]
    assert (f"{protocol.MIN_AZIMUTH_STEP_DEG:g} … {protocol.MAX_AZIMUTH_STEP_DEG:g}"
            in sc["az"][-1])
    assert sc["ch"][1] == f"float[0–{protocol.MAX_CHANNELS}]"
    assert sc["rg"][1] == "bin" and f"0–{protocol.MAX_RANGERS} rangers, 12 bytes" in sc["rg"][-1]
    assert f"0 … {protocol.MAX_DESCRIPTION_ID}" in sc["sd"][-1]
    assert f"1 … {protocol.MAX_SCAN_BEAMS}\n(`MAX_SCAN_BEAMS`)" in DOC
    assert f"≤ {protocol.MAX_POSITION_M:g}" in sc["xa"][-1] == sc["xb"][-1]


def test_the_scan_chunk_size_in_the_text_is_what_the_chunker_makes() -> None:
    """Every chunk of a lidar16 scan, with the widest envelope and a key, stays within
    the SCAN_DATAGRAM_BYTES of section 1, and the chunker fills them up to it."""
    from common.link.scans import SCAN_DATAGRAM_BYTES
    from tests.support.scan_factories import lidar_chunks

    assert f"chunk is at most **{SCAN_DATAGRAM_BYTES} bytes** with a key" in DOC
    wide = Header("slave", 2**64 - 1, 2**64 - 1, 2**64 - 1, 2**64 - 1, 2**64 - 1, 2**64 - 1)
    sizes = [len(encode(Message(wide, c), b"k" * 32)) for c in lidar_chunks()]
    assert max(sizes) <= SCAN_DATAGRAM_BYTES and max(sizes) > SCAN_DATAGRAM_BYTES - 20, sizes
