"""Valid messages and hypothesis strategies shared by the link tests."""

from __future__ import annotations

import math
import time

from hypothesis import strategies as st

from common.link.protocol import (
    ABORT_REASONS,
    MAX_BODY_RATE_RAD_S,
    MAX_POSITION_M,
    MAX_ROTOR_SPEED_RAD_S,
    MAX_VELOCITY_M_S,
    REFUSAL_REASONS,
    Command,
    CommandResult,
    Header,
    Message,
    Mode,
    Reference,
    StateReport,
)

KEY = b"test-key-0123456789abcdef"  # test-only key, never used outside tests


def header(seq: int = 1, session: int = 0xABCDEF, sender: str = "master") -> Header:
    return Header(sender, session, seq, time.monotonic_ns(), 0, 0, 0)


def reference(**kw: object) -> Reference:
    base: dict[str, object] = dict(
        xi_v=(0.5, 1.0, -0.5), xi_dot_v=(0.1, 0.0, -0.2), q_v=(1.0, 0.0, 0.0, 0.0),
        q_vpsi=(math.cos(0.2), 0.0, math.sin(0.2), 0.0), command=Command.ARM,
        command_counter=3, pilot="scripted",
    )
    base.update(kw)
    return Reference(**base)  # type: ignore[arg-type]


def state(**kw: object) -> StateReport:
    base: dict[str, object] = dict(
        xi_r=(1.0, -0.5, 1.2), xi_dot_r=(0.0, 0.1, 0.0), q_r=(0.5, 0.5, 0.5, 0.5),
        omega_r=(0.01, -0.02, 0.0), rotor_speeds_rad_s=(290.0, 291.5, 289.0, 290.2),
        mode=Mode.FLYING, failsafe="ok", armed=True, loop_hz=500.0,
        period_error_p99_ms=0.08, overruns=2, ref_age_ms=1.25, refs_accepted=1234,
        refs_rejected=5, command_ack=3, command_result=CommandResult.DONE,
    )
    base.update(kw)
    return StateReport(**base)  # type: ignore[arg-type]


def message(payload: Reference | StateReport | None = None, seq: int = 1) -> Message:
    return Message(header(seq), reference() if payload is None else payload)


# -- hypothesis strategies over *valid* messages ---------------------------------------
def _vec(n: int, bound: float) -> st.SearchStrategy[tuple[float, ...]]:
    return st.tuples(*[st.floats(-bound, bound, allow_nan=False)] * n)


def _unit_quaternions() -> st.SearchStrategy[tuple[float, ...]]:
    """Uniform-ish unit quaternions: one component of magnitude >= 0.1 at a random place."""
    comp = st.floats(-1.0, 1.0, allow_nan=False)
    big = st.floats(0.1, 1.0) | st.floats(-1.0, -0.1)

    def unit(parts: tuple[float, float, float, float, int]) -> tuple[float, ...]:
        b, x, y, z, i = parts
        q = [x, y, z]
        q.insert(i, b)
        n = math.sqrt(sum(c * c for c in q))
        return tuple(c / n for c in q)

    return st.tuples(big, comp, comp, comp, st.integers(0, 3)).map(unit)


_u64 = st.integers(0, 2**64 - 1)
_sender = st.text("abcdefghijklmnopqrstuvwxyzABCXYZ0123456789_.-", min_size=1, max_size=16)

headers = st.builds(Header, sender=_sender, session=st.integers(1, 2**64 - 1), seq=_u64,
                    stamp_ns=_u64, echo_stamp_ns=_u64, echo_hold_ns=_u64, echo_session=_u64)

references = st.builds(
    Reference, xi_v=_vec(3, MAX_POSITION_M), xi_dot_v=_vec(3, MAX_VELOCITY_M_S),
    q_v=_unit_quaternions(), q_vpsi=_unit_quaternions(), command=st.sampled_from(Command),
    command_counter=st.integers(0, 2**32 - 1),
    pilot=st.text(st.characters(codec="utf-8", categories=["L", "N", "Zs"]), max_size=32)
    .filter(str.isprintable),
)

# (cr, cw): a reason exactly with refused/aborted, from its documented list
_results = (st.sampled_from([CommandResult.NONE, CommandResult.ACCEPTED, CommandResult.DONE])
            .map(lambda r: (r, ""))
            | st.sampled_from(sorted(REFUSAL_REASONS)).map(lambda w: (CommandResult.REFUSED, w))
            | st.sampled_from(sorted(ABORT_REASONS)).map(lambda w: (CommandResult.ABORTED, w)))

# (po, ph): an H exactly while a playout is applied (wire v5)
_playouts = (st.just(("off", None))
             | st.tuples(st.sampled_from(["buffer", "timeline"]), st.floats(0, 1e4)))

states = st.builds(
    StateReport, xi_r=_vec(3, MAX_POSITION_M), xi_dot_r=_vec(3, MAX_VELOCITY_M_S),
    q_r=_unit_quaternions(), omega_r=_vec(3, MAX_BODY_RATE_RAD_S),
    rotor_speeds_rad_s=_vec(4, MAX_ROTOR_SPEED_RAD_S), mode=st.sampled_from(Mode),
    failsafe=st.sampled_from(["ok", "hold", "land", "link_lost", "geofence"]),
    armed=st.booleans(), loop_hz=st.floats(0, 1e4), period_error_p99_ms=st.floats(0, 1e3),
    overruns=_u64, ref_age_ms=st.none() | st.floats(0, 1e5), refs_accepted=_u64,
    refs_rejected=_u64, command_ack=_u64, late_fraction=st.floats(0, 1),
    extrapolated_fraction=st.floats(0, 1),
).flatmap(lambda s: _results.map(
    lambda rw: StateReport(**{**vars(s), "command_result": rw[0], "command_reason": rw[1]})
)).flatmap(lambda s: _playouts.map(
    lambda pp: StateReport(**{**vars(s), "playout": pp[0], "playout_ms": pp[1]})))

messages = st.builds(Message, header=headers, payload=references | states)
