"""Live fuzz campaigns (issue 22): a flying slave and its master under the structure-aware
fuzzer, beside an unfuzzed twin flown at the same time; every datagram accounted for.

One *campaign pair* is two hovers started together (:func:`tests.support.pairs.
fly_two_at_a_time`), same configuration, same timeline, so the machine's load is shared:

* the **fuzzed** hover: two :mod:`lab.netlab.fuzz` processes, started at link-up, make
  their cases while the drone takes off, and 0.5 s after the slave logs
  ``takeoff -> flying`` send ``count`` datagrams each, one to the slave's port (references
  broken one thing at a time) and one to the master's (state reports);
* the **twin**: the same hover, waiting the same time, unfuzzed.

That is two campaigns per pair (slave and master); a pair with a key and one without
make the four of ``make fuzz``. Each fuzzer is told what the receiver holds, read off the
logs: the genuine peer's session (``link: first session … from master``), the receiver's
own session (never echoed), and a sequence floor (:data:`STALE_FLOOR`) that is more than
the 64-wide window below the genuine peer's newest before the fuzzers start, so their
``stale`` net stays stale.

:func:`check_pair` lists every violated check (empty: passed):

* the fuzzer sent ``count`` datagrams, and not one was a surprise (its predicted reason
  not among the reasons the mutation was designed for);
* **every datagram counted under exactly one documented reason**: for every reason, the
  receiver's count lies in [predicted − drops, predicted], drops being the kernel's
  receive-buffer drops of its socket; the only other reason allowed is ``unconfirmed``
  at a keyed slave (the genuine master's references sent before it had heard the slave);
  the sum over reasons is the receiver's total of rejections;
* **nothing malformed accepted**: at most one genuine session at each end, no gap in its
  sequence numbers beyond the kernel drops (``lost``); no more references accepted than
  the master sent, no more state reports than the slave sent;
* **no crash, no failsafe**: both ends exit 0, the slave is still flying at the end;
* **no growth**: VmRSS of each process grows by less than :data:`RSS_LIMIT_KB` across
  the campaign;
* **the slave keeps flying**: hover error (RMS of ‖ξ_r − ξ_r*‖ over the fuzz window, ξ_r*
  the virtual hover point mapped to R, from the slave's truth log at 100 Hz) at most
  10 % above the twin's over the same window relative to each one's ``flying`` time,
  plus :data:`HOVER_FLOOR_M` (the emulated drone is deterministic and undisturbed: both
  errors are the same settling transient, and far into the hover they are numerically 0;
  the floor keeps the ratio of two zeros from deciding).

Command line (``make fuzz``; JSON with counts per reason)::

    python -m tests.support.fuzz_campaign --count 200000 --out build/fuzz.json
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import secrets
import shutil
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from tests.support.robustness import (
    KEY_ENV,
    PY,
    Flight,
    Procs,
    fly_master,
    rss_kb,
    udp_drops,
    wait_file,
    with_own_procs,
)

log = logging.getLogger("fuzz_campaign")

RSS_LIMIT_KB = 20 * 1024
HOVER_RATIO = 1.10
HOVER_FLOOR_M = 1e-4
RATE = 8_000.0           # per port and second
START_AFTER_FLYING_S = 0.5
#: The fuzzers' stale net uses sequence numbers 1 … STALE_FLOOR of the genuine session;
#: they are more than the 64-wide window below its newest STALE_AFTER_S after first
#: contact (at 100 Hz, with a factor 2 to spare), and the fuzzers start no earlier.
STALE_FLOOR = 32
STALE_AFTER_S = 2 * (STALE_FLOOR + 64) / 100
GENUINE_REASONS = {"slave": {"unconfirmed"}, "master": set()}
def _session_line(peer: str) -> str:
    return r"link: first session ([0-9a-f]{16}) from " + re.escape(peer)


def _session_in(path: Path, peer: str, timeout_s: float) -> tuple[int, float]:
    """(the session ``peer`` has at the owner of log ``path``, when it was first heard
    in time.monotonic())."""
    wait_file(path, _session_line(peer), timeout_s)
    seen = time.monotonic()
    m = re.search(_session_line(peer), path.read_text(errors="replace"))
    assert m, path
    return int(m.group(1), 16), seen


def _last_progress(p: Any) -> str:
    """The fuzzer's last progress line ("12000/200000 sent in 1.5 s")."""
    line = p.last(r"sent in")
    return line.split(": ", 1)[-1] if line else "making cases"


def _hover(procs: Procs, tmp: Path, *, key: bytes | None, count: int, rate: float,
           fuzz: bool, seed: int, progress: Callable[[str], None] | None,
           fuzz_done: threading.Event, shared: dict[str, float], pool: int) -> Flight:
    """One hover, fuzzed or not: the fuzzed one sets ``fuzz_done`` when its fuzzers have
    finished and puts in ``shared`` how long after its take-off that was; the twin hovers
    until as long after its own take-off (bounded), so the two windows are the same
    stretch of each hover."""
    env = {KEY_ENV: key.decode()} if key else {}
    keyset = [f'link.hmac_key_env="{KEY_ENV}"'] if key else []
    res: dict[str, Any] = {}

    def campaign(master: Any) -> None:
        m_port, s_port = master.extra_ports
        ref_session, t_ref = _session_in(tmp / "slave.log", "master", 30)
        state_session, t_state = _session_in(tmp / "master.log", "slave", 30)
        runs = {}
        if fuzz:  # the fuzzers make their cases while the drone takes off
            for end, port, peer_session, own in (("slave", s_port, ref_session, state_session),
                                                 ("master", m_port, state_session, ref_session)):
                runs[end] = procs.start(f"fuzz-{end}", [
                    PY, "-m", "lab.netlab.fuzz", "--port", str(port), "--target", end,
                    "--count", str(count), "--seconds", str(count / rate * 2 + 120),
                    "--rate", str(rate), "--seed", str(seed + (end == "master")),
                    "--peer-session", f"{peer_session:016x}",
                    "--stale-below", str(STALE_FLOOR), "--avoid-echo", f"{own:016x}",
                    "--pool", str(pool), "--go-file", str(tmp / f"go-{end}"),
                    *(["--key-env", KEY_ENV] if key else [])],
                    env=env, log_path=tmp / f"fuzz-{end}.out")
        wait_file(tmp / "slave.log", r"takeoff -> flying", 60)
        res["t_flying"] = time.monotonic()
        time.sleep(START_AFTER_FLYING_S)
        # the floor is stale once the genuine peer is 64 past it: at 100 Hz, half of it
        while time.monotonic() < max(t_ref, t_state) + STALE_AFTER_S:
            time.sleep(0.05)
        for p in runs.values():
            p.wait_for(r"cases made in", count / rate + 120)
        pids = {"master": master.pid, "slave": master.slave_pid}
        res["rss0"] = {k: rss_kb(p) for k, p in pids.items()}
        drops0 = {"master": udp_drops(m_port), "slave": udp_drops(s_port)}
        t0 = time.monotonic()
        res["t0"] = t0
        if fuzz:
            for end in runs:
                (tmp / f"go-{end}").touch()
            deadline = time.monotonic() + count / rate * 2 + 120
            while any(p.alive() for p in runs.values()) and time.monotonic() < deadline:
                time.sleep(0.5)
                if progress and int(time.monotonic() - t0) % 5 == 0:
                    progress(", ".join(f"{end} {_last_progress(p)}" for end, p in runs.items()))
                    time.sleep(0.5)
            for end, p in runs.items():
                assert p.wait(5) == 0, f"fuzzer {end} failed:\n{p.tail()}"
                _, m = p.wait_for(r"^(\{.*\})$", 5)
                res[end] = json.loads(m.group(1))
            shared["window_end_after_flying_s"] = time.monotonic() - res["t_flying"]
            fuzz_done.set()
        else:  # the twin: as long after its own take-off as the fuzzed one was fuzzed
            assert fuzz_done.wait(count / rate * 2 + 300), "the fuzzed twin never finished"
            end = res["t_flying"] + shared.get("window_end_after_flying_s", 0.0) + 0.2
            while time.monotonic() < end:
                time.sleep(0.05)
        res["t1"] = time.monotonic()
        time.sleep(1.0)  # drained
        assert master.alive(), f"master died:\n{master.tail()}"
        res["rss1"] = {k: rss_kb(p) for k, p in pids.items()}
        res["drops"] = {"master": udp_drops(m_port) - drops0["master"],
                        "slave": udp_drops(s_port) - drops0["slave"]}
        if progress:
            progress(f"{'fuzzed' if fuzz else 'twin'} hover done in "
                     f"{res['t1'] - t0:.1f} s")

    f = fly_master(procs, tmp, pilot="hover", record=False, env=env, seed=seed,
                   sets=[*keyset, "pilot.altitude_m=1.0"], stop_when=campaign)
    f.extra.update(res)
    f.extra["truth"] = str(tmp / "master.slave.json").replace(".json", ".truth.npz")
    return f


def _truth(f: Flight) -> tuple[np.ndarray, np.ndarray, float]:
    """(t_s, ξ_r, the first time in mode flying) of the slave's truth log (100 Hz)."""
    z = np.load(f.extra["truth"])
    t = z["t_ns"] / 1e9
    flying = np.flatnonzero(z["mode"] == "flying")
    assert flying.size, "the truth log never says flying"
    return t, z["xi_r"], float(t[flying[0]])


def fuzz_window(f: Flight) -> tuple[float, float]:
    """The fuzz window of flight ``f``, in seconds after its first flying sample."""
    _, _, t_fly = _truth(f)
    return f.extra["t0"] - t_fly, f.extra["t1"] - t_fly


def hover_error_m(f: Flight, rel_window: tuple[float, float]) -> float:
    """RMS of ‖ξ_r − ξ_r*‖ over [a, b] after the first flying sample of ``f``'s truth
    log (the same stretch of the settling for two flights, to 10 ms)."""
    t, x, t_fly = _truth(f)
    v = f.summary["final_virtual_position_m"]
    target = np.array([v[2], v[0], v[1]])  # ξ_r = (z_v, x_v, y_v) (3.11)
    k = (t >= t_fly + rel_window[0]) & (t <= t_fly + rel_window[1])
    assert k.sum() > 10, f"the truth log has {k.sum()} samples in the window {rel_window}"
    return float(np.sqrt(np.mean(np.sum((x[k] - target) ** 2, axis=1))))


def pair_jobs(*, key: bytes | None, count: int, seed: int, pool: int = 8_000,
              rate: float = RATE, progress: Callable[[str], None] | None = None
              ) -> dict[str, Callable[[Path], Flight]]:
    """The fuzzed hover and its twin as two flight jobs ("fuzzed", "twin") to start
    together; the twin hovers until the fuzzed one's fuzzers are done."""
    done = threading.Event()
    shared: dict[str, float] = {}

    def fuzzed(p: Procs, d: Path) -> Flight:
        try:
            return _hover(p, d, key=key, count=count, rate=rate, fuzz=True, seed=seed,
                          progress=progress, fuzz_done=done, shared=shared, pool=pool)
        finally:  # whatever happens, release the twin
            done.set()

    def twin(p: Procs, d: Path) -> Flight:
        return _hover(p, d, key=key, count=count, rate=rate, fuzz=False, seed=seed,
                      progress=progress, fuzz_done=done, shared=shared, pool=pool)

    return {"fuzzed": with_own_procs(fuzzed), "twin": with_own_procs(twin)}


def fly_pair(request: Any, tmp_factory: Any, name: str, *, key: bytes | None, count: int,
             seed: int, rate: float = RATE) -> Any:
    """A pytest module's pair (:func:`tests.support.pairs.fly_two_at_a_time`): jobs
    ``name/fuzzed`` and ``name/twin``."""
    from tests.support.pairs import fly_two_at_a_time

    jobs = pair_jobs(key=key, count=count, seed=seed, rate=rate)
    return fly_two_at_a_time(request, tmp_factory,
                             {f"{name}/{part}": job for part, job in jobs.items()})


def campaign_rows(fz: Flight, twin: Flight, *, keyed: bool, count: int) -> list[dict[str, Any]]:
    """One row per fuzzed end: what was sent, what the receiver counted, the checks' inputs."""
    x = fz.extra
    window = fuzz_window(fz)
    e_f, e_t = hover_error_m(fz, window), hover_error_m(twin, window)
    s, sl = fz.summary, fz.slave
    rows = []
    for end in ("slave", "master"):
        sent = x[end]
        observed = sl["rejected_by_reason"] if end == "slave" else s["rejected_by_reason"]
        total = sl["refs_rejected"] if end == "slave" else s["datagrams_rejected_master"]
        rows.append({
            "campaign": f"{end}_{'key' if keyed else 'crc'}", "target": end, "keyed": keyed,
            "count": count, "sent": sent["sent"], "send_errors": sent["send_errors"],
            "unique_cases": sent["unique_cases"], "wire_version": sent["wire_version"],
            "fuzz_s": round(sent["elapsed_s"], 2), "predicted_by_reason": sent["by_reason"],
            "by_family": sent["by_family"], "surprises": sent["surprises"],
            "surprise_examples": sent["surprise_examples"],
            "observed_by_reason": observed, "observed_total": total,
            "kernel_drops": x["drops"][end],
            "rss_kb_before": x["rss0"][end], "rss_kb_after": x["rss1"][end],
            "twin_rss_kb_before": twin.extra["rss0"][end],
            "twin_rss_kb_after": twin.extra["rss1"][end],
            "hover_error_m": e_f, "twin_hover_error_m": e_t,
            "hover_window_s": [round(w, 2) for w in window],
            "refs_sent": s["refs_sent"], "refs_accepted": sl["refs_accepted"],
            "slave_sent": sl["link"]["sent"], "states_received": s["states_received"],
            "slave_datagrams_received": sl["link"]["received"],
            "slave_sessions": sl["link"]["sessions"], "slave_lost": sl["link"]["lost"],
            "master_lost": s["link_lost_down"], "slave_restarts": s.get("slave_restarts"),
            "refs_unconfirmed": sl.get("refs_unconfirmed"),
            "failsafes": sl["failsafe_events"], "master_failsafes": s["failsafe_events"],
            "slave_final_mode": sl["final_mode"], "master_saw_mode": s["slave_final_mode"],
            "flight_wall_s": round(fz.wall_s, 1), "twin_wall_s": round(twin.wall_s, 1),
        })
    return rows


def check_row(r: dict[str, Any]) -> list[str]:
    """Every check of one campaign row that fails (empty list: it passed)."""
    bad: list[str] = []
    end, d = r["target"], r["kernel_drops"]
    pred, obs = r["predicted_by_reason"], r["observed_by_reason"]
    if r["sent"] != r["count"] or r["send_errors"]:
        bad.append(f"{end}: sent {r['sent']} of {r['count']}, {r['send_errors']} send errors")
    if r["surprises"]:
        bad.append(f"{end}: surprises (decoder vs design) {r['surprises']}")
    if d > r["sent"] // 10:
        bad.append(f"{end}: {d} kernel drops (> 10 % of {r['sent']})")
    genuine = GENUINE_REASONS[end] if r["keyed"] else set()
    for reason in sorted(set(pred) | set(obs)):
        p, o = pred.get(reason, 0), obs.get(reason, 0)
        if reason in genuine and not p:
            continue
        if not p - d <= o <= p:
            bad.append(f"{end}: {reason} counted {o}, sent {p} (kernel drops {d})")
    fuzz_counted = sum(v for k, v in obs.items() if k not in genuine)
    if not r["sent"] - d <= fuzz_counted <= r["sent"]:
        bad.append(f"{end}: {fuzz_counted} fuzz datagrams counted, {r['sent']} sent, {d} "
                   f"dropped: some were accepted or lost")
    if sum(obs.values()) != r["observed_total"]:
        bad.append(f"{end}: reasons sum to {sum(obs.values())}, rejections {r['observed_total']}")
    if end == "slave":
        # one session (none counted with a key: its first message was unconfirmed)
        if r["slave_sessions"] > 1 or r["slave_lost"] > d:
            bad.append(f"slave: {r['slave_sessions']} master sessions accepted, {r['slave_lost']}"
                       f" sequence numbers lost (drops {d}): something else was accepted")
        got = r.get("slave_datagrams_received")
        if got is not None and got != r["refs_accepted"] + r["observed_total"]:
            bad.append(f"slave: {got} datagrams reached it, {r['refs_accepted']} accepted + "
                       f"{r['observed_total']} rejected: some were not accounted for")
        if r["refs_accepted"] > r["refs_sent"]:
            bad.append(f"slave: accepted {r['refs_accepted']} references, the master sent "
                       f"{r['refs_sent']}")
        if r["keyed"] and obs.get("unconfirmed", 0) > 200:
            bad.append(f"slave: {obs['unconfirmed']} unconfirmed references (> 2 s of them)")
    else:
        if (r["master_lost"] or 0) > d or (r["slave_restarts"] or 0) != 0:
            bad.append(f"master: {r['master_lost']} lost, {r['slave_restarts']} slave "
                       f"restarts: something else was accepted")
        if r["states_received"] > r["slave_sent"]:
            bad.append(f"master: received {r['states_received']} state reports, the slave "
                       f"sent {r['slave_sent']}")
    if r["failsafes"] or r["master_failsafes"]:
        bad.append(f"failsafes: slave {r['failsafes']}, master {r['master_failsafes']}")
    if r["slave_final_mode"] != "flying" or r["master_saw_mode"] != "flying":
        bad.append(f"slave not flying at the end: {r['slave_final_mode']} "
                   f"(master saw {r['master_saw_mode']})")
    growth = r["rss_kb_after"] - r["rss_kb_before"]
    if growth >= RSS_LIMIT_KB:
        bad.append(f"{end}: RSS grew {growth} kB (limit {RSS_LIMIT_KB})")
    if r["hover_error_m"] > HOVER_RATIO * r["twin_hover_error_m"] + HOVER_FLOOR_M:
        bad.append(f"hover error {r['hover_error_m']:.5f} m, unfuzzed twin "
                   f"{r['twin_hover_error_m']:.5f} m (limit x{HOVER_RATIO} + {HOVER_FLOOR_M} m)")
    return bad


def _campaign_pairs(count: int, seed: int, progress: Callable[[str], None],
                    tmp: Path, pool: int) -> list[dict[str, Any]]:
    """make fuzz: the two pairs (no key, key), one after the other; every row."""
    from concurrent.futures import ThreadPoolExecutor

    rows: list[dict[str, Any]] = []
    for keyed in (False, True):
        key = secrets.token_hex(32).encode() if keyed else None
        tag = "key" if keyed else "crc"
        dirs = {part: tmp / f"{tag}-{part}" for part in ("fuzzed", "twin")}
        for d in dirs.values():  # fresh: the slave appends to its log, and an old
            shutil.rmtree(d, ignore_errors=True)  # session line would be read first
            d.mkdir(parents=True)
        t0 = time.monotonic()
        jobs = pair_jobs(key=key, count=count, seed=seed, pool=pool, progress=progress)
        with ThreadPoolExecutor(max_workers=2) as ex:
            futs = {part: ex.submit(job, dirs[part]) for part, job in jobs.items()}
            fz, twin = futs["fuzzed"].result(), futs["twin"].result()
        progress(f"pair {tag}: {time.monotonic() - t0:.1f} s")
        for r in campaign_rows(fz, twin, keyed=keyed, count=count):
            r["pair_wall_s"] = round(time.monotonic() - t0, 1)
            r["failures"] = check_row(r)
            rows.append(r)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m tests.support.fuzz_campaign",
        description="The four live fuzz campaigns (slave and master, with and without a key), "
                    "each beside an unfuzzed twin hover; JSON with counts per reason.")
    ap.add_argument("--count", type=int, default=200_000, help="datagrams per campaign")
    ap.add_argument("--seed", type=int, default=22)
    ap.add_argument("--pool", type=int, default=20_000,
                    help="unique cases per fuzzer (made while the drone takes off; the "
                         "stream cycles through them)")
    ap.add_argument("--out", type=Path, default=Path("build/fuzz.json"))
    ap.add_argument("--work", type=Path, default=Path("build/fuzz"),
                    help="logs and summaries of the flights")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s fuzz: %(message)s")
    if not 1 <= args.count <= 2_000_000:
        print(f"fuzz_campaign: --count must be in 1..2000000, got {args.count}", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    rows = _campaign_pairs(args.count, args.seed, log.info, args.work, args.pool)
    out = {"count_per_campaign": args.count, "rate_per_s": RATE, "seed": args.seed,
           "unique_cases_per_fuzzer": args.pool,
           "wall_s": round(time.monotonic() - t0, 1), "campaigns": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")
    failed = 0
    for r in rows:
        status = "ok" if not r["failures"] else "FAILED: " + "; ".join(r["failures"])
        failed += bool(r["failures"])
        print(f"{r['campaign']:>11}: sent {r['sent']}, drops {r['kernel_drops']}, hover "
              f"{r['hover_error_m']:.5f} m (twin {r['twin_hover_error_m']:.5f} m), RSS "
              f"{r['rss_kb_before']}->{r['rss_kb_after']} kB, {status}")
        print(f"{'':>13}counted by reason: {r['observed_by_reason']}")
    print(f"fuzz: {len(rows) - failed}/{len(rows)} campaigns passed in {out['wall_s']} s; "
          f"{args.out}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
