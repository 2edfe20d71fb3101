"""``python -m lab.soak``: fly for an hour with everything on and sample it every minute.

What flies: ``make run``'s configuration — ``python -m master --spawn-slave --realtime
--record`` with the operator page served — plus ``--summary``, the user-space relay
(:mod:`lab.netlab.relay`, through ``--impair``; default ``delay 40ms 10ms loss 2%``,
a mildly impaired link) and the scripted **hover** pilot, which takes off and
holds its spot for as long as the run lasts. Hover, not a repeated square: the square
pilot lands and disarms after one lap, and at one sample a minute the phases of a 40 s
lap would alias into the per-minute samples of error and timing, where a drift is what
is looked for. The page is open in Debian's headless Chromium (Playwright,
``/usr/bin/chromium``) for the whole run, and read once a minute (its status fields).

Every ``--sample-s`` (60 s) it records, for the master, its page process and the slave:
RSS (and its split by kind of mapping, :func:`lab.soak.probe.rss_by_kind`), open file
descriptors, threads, CPU time and the bytes of the deleted files they hold open (the
spools of :mod:`common.spool`); the load average; the sizes of the MCAP flight log, the master's
and the slave's logs and the status file; and the master's ``--status`` line (master/
status.py) for the interval: the master loop's period percentiles and overruns, the
slave's reported period-error p99 and overruns, the tracking error's RMS, the RTT. One
progress line per sample; the JSON (``--out``) is rewritten at every sample, so an
interrupted soak keeps what it measured. At the end the master is stopped with SIGINT
(it stops its slave and writes the summaries), the verdicts of :mod:`lab.soak.judge`
are added and the figure (:mod:`lab.soak.plot`) is drawn. Exit status 0 when every
criterion passed, 1 when one failed, 2 when the flight could not be started.

Bounded: the master gets ``--duration`` (the soak's length + 2 min) as a backstop, every
wait has a timeout, and on exit, Ctrl-C or SIGTERM the master (its group) and the slave
are stopped, then killed.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from lab.browser import CHROMIUM, chromium_context
from lab.soak import judge
from lab.soak.probe import file_size, proc_sample, rss_by_kind

log = logging.getLogger("lab.soak")

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "configs" / "default.toml"
URL_RE = re.compile(r"^UI: (http://127\.0\.0\.1:\d+)", re.M)
SLAVE_RE = re.compile(r"slave started, pid (\d+)")
PAGE_RE = re.compile(r"operator page at \S+ \(pid (\d+)\)")
#: The status fields of the page (td[data-field]), read once a sample.
JS_FIELDS = """() => Object.fromEntries([...document.querySelectorAll('td[data-field]')]
    .map(td => [td.dataset.field, td.innerText.trim()]))"""
PROCS = ("master", "page", "slave")
#: How long the page may take to draw its status fields before the samples start (s).
PAGE_READY_S = 120.0
#: Loop-timing series judged for growth: (name, absolute tolerance) — see lab.soak.judge.
TIMING = (("master_period_ms_p99", 1.0), ("master_overruns", 5.0),
          ("slave_period_error_p99_ms", 0.1), ("slave_overruns", 5.0))
#: Text logs: the most they may grow after the warm-up (bytes/min; warnings only).
TEXT_LOG_MAX_BYTES_PER_MIN = 20_000.0


class Stop:
    """SIGINT / SIGTERM: end the soak at the next wait (a second one: at once)."""

    def __init__(self) -> None:
        self.reason: str | None = None
        self.event = threading.Event()

    def handle(self, signum: int, _frame: object) -> None:
        if self.reason is not None:
            raise KeyboardInterrupt
        self.reason = signal.Signals(signum).name
        self.event.set()


def free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def master_command(args: argparse.Namespace, d: Path) -> list[str]:
    """The master's command line (make run's flags, plus what the soak reads)."""
    udp = {free_port(socket.SOCK_DGRAM) for _ in range(4)}
    m, s = sorted(udp)[:2]
    sets = [f"link.master_port={m}", f"link.slave_port={s}",
            f"link.zenoh_port={free_port(socket.SOCK_STREAM)}",
            f"ui.port={free_port(socket.SOCK_STREAM)}", f'master.log_dir="{d}"']
    cmd = [sys.executable, "-m", "master", "--config", str(args.config), "--spawn-slave",
           "--pilot", args.pilot, "--realtime", "--record", str(d / "soak.mcap"),
           "--summary", str(d / "summary.json"), "--status", str(d / "status.jsonl"),
           "--status-every", f"{args.sample_s:g}",
           "--duration", f"{args.minutes * 60 + 120:g}"]
    if args.impair:
        cmd += ["--impair", args.impair, "--seed", str(args.seed)]
    for x in sets:
        cmd += ["--set", x]
    return cmd


def wait_text(path: Path, pattern: re.Pattern[str], timeout_s: float,
              proc: subprocess.Popen[bytes], stop: Stop) -> re.Match[str]:
    """Until ``pattern`` appears in the file ``path``; a clear error when the master
    exits or ``timeout_s`` passes first."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and stop.reason is None:
        with contextlib.suppress(OSError):
            if m := pattern.search(path.read_text(errors="replace")):
                return m
        if proc.poll() is not None:
            raise RuntimeError(f"the master exited ({proc.returncode}) before "
                               f"{pattern.pattern!r} (see {path})")
        stop.event.wait(0.2)
    raise RuntimeError(f"no {pattern.pattern!r} in {path} within {timeout_s:.0f} s")


def last_status(path: Path) -> dict[str, Any] | None:
    """The newest whole line of the master's ``--status`` file."""
    try:
        lines = path.read_text().splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        with contextlib.suppress(ValueError):
            out: dict[str, Any] = json.loads(line)
            return out
    return None


@contextlib.contextmanager
def browser_page(url: str, profile: Path) -> Iterator[Any]:
    """The operator page in Debian's headless Chromium (Playwright), kept at nice 0."""
    if not os.access(CHROMIUM, os.X_OK):
        raise RuntimeError(f"no {CHROMIUM}: run `make chromium` (or pass --no-browser)")
    with chromium_context(profile, 1.0) as ctx:
        page = ctx.pages[0] if ctx.pages else ctx.new_page()
        page.goto(url, timeout=60_000)
        # the samples start once the page shows its status fields: loaded is not drawn
        # (at idle priority, beside make test's flights, the first sample 10 s after the
        # load found the table not yet there)
        page.wait_for_function(f"() => Object.keys(({JS_FIELDS})()).length > 0",
                               timeout=PAGE_READY_S * 1e3)
        yield page


def page_fields(page: Any) -> dict[str, str] | None:
    """The page's status fields now (None without a page, or when it does not answer)."""
    if page is None:
        return None
    try:
        out: dict[str, str] = page.evaluate(JS_FIELDS)
        return out
    except Exception as exc:  # a dead page is a finding, not a crash
        log.warning("the page did not answer: %s", exc)
        return None


def sample(t_min: float, pids: dict[str, int], d: Path, status: dict[str, Any] | None,
           fields: dict[str, str] | None) -> dict[str, Any]:
    """One row: the processes, the file sizes, the master's status line, the page."""
    row: dict[str, Any] = {"t_min": round(t_min, 3), "wall": time.strftime(
        "%H:%M:%S", time.gmtime()), "loadavg_1m": float(Path("/proc/loadavg").read_text()
                                                      .split()[0])}
    for name, pid in pids.items():
        s = proc_sample(pid)
        row[name] = None if s is None else {
            "rss_mb": round(s.rss_mb, 2), "fds": s.fds, "threads": s.threads,
            "cpu_s": round(s.cpu_s, 2), "deleted_open_bytes": s.deleted_open_bytes,
            "rss_by_kind_mb": rss_by_kind(pid)}
    row["files"] = {k: file_size(d / f) for k, f in (
        ("mcap", "soak.mcap"), ("master_log", "master.log"), ("slave_log", "slave.log"),
        ("status", "status.jsonl"), ("master_out", "master.out"))}
    st = status or {}
    ml, sl, er = st.get("master_loop") or {}, st.get("slave") or {}, st.get("error") or {}
    row["status_t_s"] = st.get("t_s")
    row["master_period_ms_p99"] = ml.get("period_ms_p99")
    row["master_period_ms_max"] = ml.get("period_ms_max")
    row["master_overruns"] = ml.get("overruns")
    row["slave_period_error_p99_ms"] = sl.get("period_error_p99_ms")
    row["slave_overruns_total"] = sl.get("overruns")
    row["slave_mode"] = sl.get("mode")
    row["error_rms_m"] = er.get("rms_m")
    row["rtt_ms_p50"] = (st.get("link") or {}).get("rtt_ms_p50")
    row["page_fields"] = None if fields is None else len(fields)
    return row


def with_overrun_deltas(rows: list[dict[str, Any]]) -> None:
    """``slave_overruns``: the slave's overruns in each interval (its reports carry the
    whole run's count)."""
    prev: int | None = None
    for r in rows:
        tot = r.get("slave_overruns_total")
        r["slave_overruns"] = None if tot is None or prev is None else max(0, tot - prev)
        prev = tot if tot is not None else prev


def verdicts(rows: list[dict[str, Any]], warmup_min: float, rss_limit_mb: float
             ) -> dict[str, Any]:
    """Every criterion of :mod:`lab.soak.judge` on the rows; ``passed``: all of them."""
    t = [r["t_min"] for r in rows]
    rss = {p: judge.rss_growth(t, [(r.get(p) or {}).get("rss_mb") for r in rows],
                           warmup_min=warmup_min, limit_mb=rss_limit_mb).as_dict()
           for p in PROCS}
    timing = {k: judge.no_growth(t, [r.get(k) for r in rows], warmup_min=warmup_min,
                             abs_tol=tol).as_dict() for k, tol in TIMING}
    mcap = judge.linear_growth(t, [r["files"]["mcap"] for r in rows],
                           warmup_min=warmup_min).as_dict()
    text: dict[str, Any] = {}
    for k in ("master_log", "slave_log"):
        lin = judge.linear_growth(t, [r["files"][k] for r in rows], warmup_min=warmup_min)
        rate = lin.rate_bytes_per_min
        text[k] = {**lin.as_dict(), "max_bytes_per_min": TEXT_LOG_MAX_BYTES_PER_MIN,
                   "passed": rate is not None and rate <= TEXT_LOG_MAX_BYTES_PER_MIN}
    passed = (all(v["passed"] for v in rss.values())
              and all(v["passed"] for v in timing.values())
              and mcap["passed"] and all(v["passed"] for v in text.values()))
    return {"rss": rss, "timing": timing, "mcap": mcap, "text_logs": text,
            "passed": passed}


def progress(r: dict[str, Any]) -> str:
    def mb(p: str) -> str:
        s = r.get(p)
        return "gone" if s is None else f"{s['rss_mb']:.1f}"

    def num(k: str, fmt: str) -> str:
        v = r.get(k)
        return "-" if v is None else format(v, fmt)

    mcap = r["files"]["mcap"]
    return (f"soak {r['t_min']:6.1f} min  RSS MB master {mb('master')} page {mb('page')} "
            f"slave {mb('slave')}  fds {(r.get('master') or {}).get('fds', '-')}/"
            f"{(r.get('slave') or {}).get('fds', '-')}  mcap "
            f"{(mcap or 0) / 1e6:.1f} MB  master p99 {num('master_period_ms_p99', '.2f')} ms"
            f"  slave p99 {num('slave_period_error_p99_ms', '.3f')} ms  e "
            f"{num('error_rms_m', '.2e')} m  load {r['loadavg_1m']:.2f}")


def write_json(path: Path, doc: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1, allow_nan=False, default=str) + "\n")
    tmp.replace(path)


def stop_master(proc: subprocess.Popen[bytes], slave_pid: int | None) -> int | None:
    """SIGINT to the master's group (it stops its slave, writes the summaries), then
    SIGKILL to what is left, the slave (its own session) included."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=90)
        except subprocess.TimeoutExpired:
            log.warning("the master did not stop within 90 s of SIGINT: killing it")
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    if slave_pid is not None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(slave_pid, 0)
            time.sleep(5)  # the master stops it itself; give it time
            os.kill(slave_pid, signal.SIGKILL)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=10)
    return proc.returncode


def soak(args: argparse.Namespace, stop: Stop) -> int:
    d = Path(args.dir)
    d.mkdir(parents=True, exist_ok=True)
    for f in ("soak.mcap", "master.log", "slave.log", "status.jsonl", "summary.json",
              "master.out"):
        with contextlib.suppress(FileNotFoundError):
            (d / f).unlink()
    cmd = master_command(args, d)
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"}
    out = (d / "master.out").open("wb")
    doc: dict[str, Any] = {
        "minutes": args.minutes, "sample_s": args.sample_s, "warmup_min": args.warmup_min,
        "pilot": args.pilot, "impair": args.impair, "browser": not args.no_browser,
        "command": cmd, "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "cpus": os.cpu_count(), "rows": []}
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, start_new_session=True)
    slave_pid: int | None = None
    rows: list[dict[str, Any]] = doc["rows"]
    try:
        url = wait_text(d / "master.out", URL_RE, 180, proc, stop).group(1)
        slave_pid = int(wait_text(d / "master.out", SLAVE_RE, 30, proc, stop).group(1))
        page_pid = int(wait_text(d / "master.log", PAGE_RE, 60, proc, stop).group(1))
        wait_text(d / "master.log", re.compile("link up after"), 120, proc, stop)
        pids = {"master": proc.pid, "page": page_pid, "slave": slave_pid}
        doc["pids"] = pids
        print(f"soak: master {proc.pid}, page {page_pid}, slave {slave_pid}, {url}; "
              f"{args.minutes:g} min, a sample every {args.sample_s:g} s -> {args.out}",
              flush=True)
        with contextlib.ExitStack() as es:
            page = None if args.no_browser else es.enter_context(
                browser_page(url, d / "chromium-profile"))
            t0 = time.monotonic()
            k = 0
            while stop.reason is None:
                k += 1
                t_next = t0 + k * args.sample_s
                if stop.event.wait(max(0.0, t_next - time.monotonic())):
                    break
                rows.append(sample((time.monotonic() - t0) / 60.0, pids, d,
                                   last_status(d / "status.jsonl"), page_fields(page)))
                with_overrun_deltas(rows)
                print(progress(rows[-1]), flush=True)
                write_json(Path(args.out), doc)
                if proc.poll() is not None:
                    print(f"soak: the master exited ({proc.returncode}) at "
                          f"{rows[-1]['t_min']:.1f} min", flush=True)
                    break
                if k * args.sample_s >= args.minutes * 60:
                    break
    except RuntimeError as exc:
        print(f"soak: {exc}", file=sys.stderr)
        stop_master(proc, slave_pid)
        return 2
    finally:
        if proc.poll() is None:
            doc["master_exit"] = stop_master(proc, slave_pid)
        else:
            doc["master_exit"] = proc.returncode
            stop_master(proc, slave_pid)
        out.close()
    doc["ended"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    doc["stopped_by"] = stop.reason or "done"
    with contextlib.suppress(OSError, ValueError):
        s = json.loads((d / "summary.json").read_text())
        doc["summary"] = {k: s.get(k) for k in (
            "duration_s", "rms_position_error_m", "max_position_error_m", "error_samples",
            "failsafe_events", "slave_restarts", "loop_hz", "loop_period_ms_p99",
            "loop_overruns", "late_ticks", "slave_overruns", "slave_period_error_p99_ms_final",
            "link_loss_ratio_down", "stopped_by")}
    doc["verdicts"] = verdicts(rows, args.warmup_min, args.rss_limit_mb)
    write_json(Path(args.out), doc)
    if args.figure:
        from lab.soak.plot import soak_figure

        print(f"soak: figure {soak_figure(doc, args.figure)}")
    v = doc["verdicts"]
    print("soak: " + ("PASSED" if v["passed"] else "FAILED") + "  RSS growth MB " + ", ".join(
        f"{p} {v['rss'][p]['growth_mb']}" for p in PROCS) + "; timing " + ", ".join(
        f"{k} {'ok' if x['passed'] else 'GREW'}" for k, x in v["timing"].items())
        + f"; mcap {v['mcap']['rate_bytes_per_min']} B/min "
        + ("linear" if v["mcap"]["passed"] else "NOT linear") + f" -> {args.out}")
    return 0 if v["passed"] else 1


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m lab.soak", description="Fly for an hour (make run's "
        "configuration, the page open in headless Chromium, recording, through the relay) "
        "and sample RSS, open files, log sizes, loop timing and error every minute; judge "
        "memory growth, timing drift and log growth (lab/soak/judge.py).")
    ap.add_argument("--minutes", type=float, default=60.0, help="flight length (default 60)")
    ap.add_argument("--out", default="build/soak.json", help="the JSON written")
    ap.add_argument("--figure", default="build/soak.png",
                    help="the figure written ('' for none)")
    ap.add_argument("--dir", default="build/soak",
                    help="logs, flight record, status and summary of the run")
    ap.add_argument("--sample-s", type=float, default=60.0,
                    help="seconds between samples (default 60)")
    ap.add_argument("--warmup-min", type=float, default=5.0,
                    help="minutes left out of the verdicts (default 5)")
    ap.add_argument("--rss-limit-mb", type=float, default=10.0,
                    help="allowed RSS growth per process after the warm-up (default 10)")
    ap.add_argument("--impair", default="delay 40ms 10ms loss 2%",
                    help="relay impairment both ways ('' for a direct link)")
    ap.add_argument("--seed", type=int, default=22, help="impairment seed")
    ap.add_argument("--pilot", choices=["hover", "square"], default="hover",
                    help="scripted pilot (default hover; square lands after one lap)")
    ap.add_argument("--config", default=str(CONFIG), help="TOML config file")
    ap.add_argument("--no-browser", action="store_true",
                    help="do not open the page in Chromium")
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if not args.minutes > 0:
        ap.error(f"--minutes must be > 0, got {args.minutes}")
    if not 1.0 <= args.sample_s <= 3600.0:
        ap.error(f"--sample-s must be in [1, 3600] s, got {args.sample_s}")
    if args.warmup_min < 0 or args.warmup_min >= args.minutes:
        ap.error(f"--warmup-min must be in [0, --minutes), got {args.warmup_min}")
    if not Path(args.config).is_file():
        ap.error(f"--config {args.config}: no such file")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: "
                        "%(message)s")
    stop = Stop()
    signal.signal(signal.SIGINT, stop.handle)
    signal.signal(signal.SIGTERM, stop.handle)
    try:
        return soak(args, stop)
    except KeyboardInterrupt:
        print("soak: interrupted twice; the processes were stopped", file=sys.stderr)
        return 130
