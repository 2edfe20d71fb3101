"""docs/results.md, generated from the JSON files the measurements commit under figures/.

``python -m lab.results --out docs/results.md`` (``make docs``) reads every committed
measurement JSON and renders it as Markdown tables: rows in a fixed order, keys sorted,
numbers in fixed formats, so the same JSON always gives the same bytes.
``tests/docs/test_results_doc.py`` regenerates the page in memory and fails when the
committed page differs, so no number on that page can be hand-copied or go stale.

A new measurement that commits a JSON file under figures/ needs a renderer in ``SOURCES``;
until it has one, :func:`render` refuses to run (the error names the file).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parent.parent
GENERATOR = "python -m lab.results --out docs/results.md"
DASH = "—"


# ---------------------------------------------------------------- number formats


def num(x: Any, fmt: str = ".3g") -> str:
    """A number in a fixed format; None as a dash; booleans as yes / no."""
    if x is None:
        return DASH
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int | float):
        return format(float(x), fmt)
    raise TypeError(f"expected a number, got {x!r} ({type(x).__name__}); fix the JSON or "
                    "its renderer in lab/results.py")


def ms(x: Any) -> str:
    return num(x, ".0f")


def metres(x: Any) -> str:
    return num(x, ".3f")


def seconds(x: Any) -> str:
    return num(x, ".3g")


def table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |" for row in rows]
    return out


def need(obj: Mapping[str, Any], key: str, where: str) -> Any:
    if key not in obj:
        raise KeyError(f"{where}: key {key!r} missing (keys: {', '.join(sorted(obj))}); "
                       "re-run the measurement that writes it")
    return obj[key]


# ---------------------------------------------------------------- chapter 4


def _figure_key(row: Mapping[str, Any]) -> tuple[tuple[int, ...], str]:
    """Thesis figure order: "4.8-4.10" sorts as (4, 8), after (4, 6) and before (4, 11)."""
    first = str(row.get("thesis_figures", "")).split("-")[0].split(" ")[0]
    parts = tuple(int(p) for p in first.split(".") if p.isdigit())
    return parts or (10**6,), str(row["scenario"])


def chapter4(data: Any, where: str) -> list[str]:
    rows = sorted(data, key=_figure_key)
    out = [
        "Each scenario runs three rows at once: **free** (no delay), **delay** (the plain "
        "controller with its input delayed by h) and **pre** (the predictor-based controller, "
        "same delay). Errors are against *free shifted by h*; a diverged run is frozen at "
        "blow-up, so its RMS only means \"very large\". h* is the analytic delay margin of "
        "the linearised loop (the smallest over its loops).",
        "",
    ]
    out += table(
        ["scenario", "thesis fig.", "quantity", "h [s]", "RMS delay", "RMS pre", "max delay",
         "max pre", "delay diverged", "analytic h* [s]", "h* agrees"],
        [[str(need(r, "scenario", where)), str(r.get("thesis_figures", DASH)),
          str(r.get("quantity", DASH)), seconds(r["delay_s"]), num(r["rms_delay_m"]),
          num(r["rms_pre_m"]), num(r["max_delay"]), num(r["max_pre"]),
          num(r["delay_diverged"]), seconds(r["analytic_margin_s"]),
          num(r["agrees_with_margin"])] for r in rows])
    out += ["", "Per-loop analytic margins, settling times and notes:", ""]
    out += table(
        ["scenario", "h* per loop [s]", "oscillations delay / pre",
         "settling free / delay / pre [s]", "notes"],
        [[str(r["scenario"]),
          ", ".join(f"{k} {seconds(v)}" for k, v in sorted(r["analytic_margins_s"].items())),
          f"{r['delay_oscillations']} / {r['pre_oscillations']}",
          " / ".join(num(r[k], ".4g") for k in
                     ("settling_free_s", "settling_delay_s", "settling_pre_s")),
          str(r.get("notes", ""))] for r in rows])
    return out


# ---------------------------------------------------------------- delay margins


def delay_margins(data: Any, where: str) -> list[str]:
    results: Mapping[str, list[Mapping[str, Any]]] = need(data, "results", where)
    scenarios = sorted(results)
    configs: list[str] = []          # in the order the sweep lists them (a list: ordered data)
    for s in scenarios:
        for row in results[s]:
            if row["config"] not in configs:
                configs.append(row["config"])

    def cell(row: Mapping[str, Any] | None) -> str:
        if row is None:
            return DASH
        if row.get("capped_at_s") is not None:
            return f"≥ {seconds(row['capped_at_s'])} s"
        return f"{seconds(row['stable_up_to_s'])}–{seconds(row['unstable_at_s'])} s"

    by = {(s, r["config"]): r for s in scenarios for r in results[s]}
    dts = data.get("dt_s", {})
    out = [
        "Largest stable delay h (h1 = h2 = h), bracketed by bisection over batched "
        "simulations: each cell gives the largest delay found stable and the smallest found "
        "unstable; \"≥\" means stable up to the cap of the search. \"estimate ±20 %\" flies "
        "the predictor with a wrong delay estimate, \"mass\" and \"inertia\" with a wrong "
        "model.",
        "",
        "Step sizes: " + ", ".join(f"{s} {seconds(dts[s])} s" for s in sorted(dts)) + ".",
        "",
    ]
    out += table(["configuration", *scenarios],
                 [[c, *[cell(by.get((s, c))) for s in scenarios]] for c in configs])
    return out


# ---------------------------------------------------------------- live compensation


def _config_name(row: Mapping[str, Any]) -> str:
    name = f"{row['control']} {row['predictor']}"
    if row["control"] == "onboard":
        name = "onboard lead " + ("on" if row["lead"] else "off")
    if float(row.get("delay_scale", 1.0)) != 1.0:
        name += f", ĥ × {num(row['delay_scale'], '.1f')}"
    return name


def compensation(data: Any, where: str) -> list[str]:
    rows: list[Mapping[str, Any]] = need(data, "rows", where)
    ordered = sorted(rows, key=lambda r: (r["control"], r["predictor"], bool(r["lead"]),
                                          float(r.get("delay_scale", 1.0)) != 1.0,
                                          float(r.get("delay_scale", 1.0)),
                                          float(r["delay_ms_each_way"])))
    margin = need(data, "analytic_delay_margin_s", where)
    out = [
        f"The square flown by the real master and slave over the relay for "
        f"{num(data.get('duration_s'), '.0f')} s per flight, each way a constant delay "
        f"(jitter {num(data.get('jitter_ms'), '.0f')} ms). Loop delay: measured H_up + H_down "
        "(onboard: ĥ_up, the up-link age the slave reports). rms_m is the real drone against "
        "the virtual one, rms_shifted_m against the virtual drone ĥ_up earlier. \"Diverged\" "
        "is a slave fallback or an error above 1 m.",
        "",
        "Analytic delay margin of the translational ground loop: "
        + ", ".join(f"{k} {ms(1000 * v)} ms" for k, v in sorted(margin.items())) + ".",
        "",
    ]
    out += table(
        ["configuration", "delay each way [ms]", "loop delay [ms]", "rms_m", "rms_shifted_m",
         "max_m", "diverged", "failsafe", "mission done"],
        [[_config_name(r), ms(r["delay_ms_each_way"]), ms(r["loop_delay_ms"]),
          metres(r["rms_m"]), metres(r["rms_shifted_m"]), metres(r["max_m"]),
          num(r["diverged"]), num(r["failsafe"]), num(r["mission_done"])] for r in ordered])
    edges: Mapping[str, Mapping[str, Any]] = need(data, "edges", where)
    out += ["", "Stability edges (loop delay):", ""]
    out += table(["configuration", "stable to [ms]", "fails at [ms]"],
                 [[k, ms(v["stable_to_ms"]), ms(v["fails_at_ms"])]
                  for k, v in sorted(edges.items())])
    base = edges.get("ground none", {}).get("fails_at_ms")
    if base:
        out += ["", "Against the loop delay at which ground control without a predictor "
                f"fails ({ms(base)} ms):", ""]
        out += table(["configuration", "stable to ÷ that"],
                     [[k, num(v["stable_to_ms"] / base, ".1f") + "×"]
                      for k, v in sorted(edges.items()) if k.startswith("ground ftc")])
    return out


# ---------------------------------------------------------------- certified margins


def _lmi_config(row: Mapping[str, Any]) -> str:
    parts = [row["predictor"]]
    if isinstance(row["epsilon"], list):  # certified for every ε of the interval at once
        lo, hi = row["epsilon"]
        parts.append(f"every ε in [{num(lo, '+.1f')}, {num(hi, '+.1f')}]")
    elif row["epsilon"]:
        parts.append(f"ε {num(row['epsilon'], '+.1f')}")
    par = row["scaled_parameter"]
    scale = row["mass_scale"] if par == "mass" else row["inertia_scale"]
    if row["scale_box"]:
        lo, hi = row["scale_box"]
        parts.append(f"{par} box {num(lo, '.1f')}–{num(hi, '.1f')}")
    elif scale != 1.0:
        parts.append(f"{par} × {num(scale, '.1f')}")
    if row["delay"] != "constant" and not isinstance(row["epsilon"], list):
        parts.append(row["delay"])
    return ", ".join(parts)


def margins_lmi(data: Any, where: str) -> list[str]:
    rows: list[Mapping[str, Any]] = need(data, "rows", where)
    summary: Mapping[str, Mapping[str, Any]] = need(data, "summary", where)
    live: Mapping[str, Any] = need(data, "live", where)

    def ratio(r: Mapping[str, Any]) -> str:
        if r["h_certified_s"] is None or r["h_exact_s"] is None:
            return DASH
        return num(r["h_certified_s"] / r["h_exact_s"], ".3f")

    def cert(r: Mapping[str, Any]) -> str:
        if r["h_certified_s"] is None:
            return DASH
        prefix = "≥ " if r["solver_status"] == "certified_to_cap" else ""
        return prefix + num(r["h_certified_s"], ".4g")

    def exact(r: Mapping[str, Any]) -> str:
        if r["h_exact_s"] is None:
            return f"> {num(r['h_cap_s'], '.3g')}" if r["solver_status"] != "not_hurwitz" else DASH
        return num(r["h_exact_s"], ".4g")

    def meas(r: Mapping[str, Any]) -> str:
        if r["h_measured_s"] is None:
            return DASH
        if r["h_measured_capped"]:
            return f"≥ {num(r['h_measured_s'], '.3g')}"
        return f"{num(r['h_measured_s'], '.3g')}–{num(r['h_measured_unstable_s'], '.3g')}"

    out = [
        "Largest delay h [s] certified by the Wirtinger-based Lyapunov–Krasovskii LMI "
        "(bisection), the exact margin from the characteristic quasi-polynomial, and the "
        "measured bracket (largest stable – smallest unstable; offline experiment for the "
        "chapter-4 loops, live sweep's loop delay for the ground loop). \"≥\" is the cap of "
        "the search; a box row is certified for every scale in the box at once. What the "
        "certificate covers: [margins.md](margins.md).",
        "",
        f"Live ground loop (x axis): m = {num(live['mass_kg'], '.3g')} kg, "
        f"K_p = {num(live['K_p'], '.3g')}, K_d = {num(live['K_d'], '.3g')}; attitude "
        f"response τ_A = {num(live['attitude_lag_s'] * 1e3, '.1f')} ms (first moment), fit "
        f"ω_n = {num(live['omega_n_rad_s'], '.3g')} rad/s, ζ = {num(live['zeta'], '.3g')} "
        f"(RMS {num(live['fit_rms'], '.2g')}).",
        "",
    ]
    out += table(["loop", "configuration", "certified", "exact", "certified ÷ exact",
                  "measured", "status"],
                 [[r["loop"], _lmi_config(r), cert(r), exact(r), ratio(r), meas(r),
                   r["solver_status"]] for r in rows])
    live_rows = {(r["loop"], r["predictor"], r["epsilon"]): r for r in rows
                 if r["loop"].startswith("ground_loop") and r["delay"].startswith("constant")
                 and not isinstance(r["epsilon"], list)
                 and r["scale_box"] is None and r["mass_scale"] == 1.0}
    keys = sorted({(p, e) for _l, p, e in live_rows}, key=lambda k: (k[0] != "none", k[1]))

    def live_cell(loop: str, key: tuple[str, float], what: Callable[[Mapping[str, Any]], str]
                  ) -> str:
        r = live_rows.get((loop, *key))
        return DASH if r is None else what(r)

    out += ["", "The live ground loop against the live sweep (loop delay, s): the two "
            "models of the attitude loop, its equivalent delay τ_A (`ground_loop`, LMI and "
            "exact) and its rational fit (`ground_loop_attitude_fit`; exact only with the "
            "predictor, see margins.md).", ""]
    out += table(["predictor", "measured stable – diverged", "certified, τ_A delay",
                  "exact, τ_A delay", "certified, fit", "exact, fit"],
                 [[f"{p}" + (f", ĥ × {num(1 + e, '.1f')}" if e else ""),
                   live_cell("ground_loop", (p, e), meas),
                   live_cell("ground_loop", (p, e), cert),
                   live_cell("ground_loop", (p, e), exact),
                   live_cell("ground_loop_attitude_fit", (p, e), cert),
                   live_cell("ground_loop_attitude_fit", (p, e), exact)] for p, e in keys])
    ivs = [r for r in rows if isinstance(r["epsilon"], list)]
    if ivs:
        def point(r: Mapping[str, Any], e: float) -> Mapping[str, Any] | None:
            return next((p for p in rows if p["loop"] == r["loop"] and p["predictor"] == "ftc"
                         and p["epsilon"] == e and p["scale_box"] is None
                         and p["delay"] == "constant"
                         and p["mass_scale"] == p["inertia_scale"] == 1.0), None)

        def pcert(r: Mapping[str, Any], e: float) -> str:
            p = point(r, e)
            return DASH if p is None else cert(p)

        lo, hi = ivs[0]["epsilon"]
        out += ["", f"One certificate for every ε in [{num(lo, '+.1f')}, {num(hi, '+.1f')}] "
                "at once (the FTC predictor, ĥ = (1 + ε) h; LMI (L7)) against the pointwise "
                "certificates of the two ends and the smallest exact margin over nine ε of "
                "the interval (s):", ""]
        out += table(["loop", "certified, whole interval", f"pointwise, ε {num(lo, '+.1f')}",
                      f"pointwise, ε {num(hi, '+.1f')}", "exact, worst ε", "worst ε",
                      "certified ÷ exact"],
                     [[r["loop"], cert(r), pcert(r, lo), pcert(r, hi), exact(r),
                       num(r["epsilon_worst"], "+.2f"), ratio(r)] for r in ivs])
    tv = [r for r in rows if r["predictor"] == "ftc" and r["delay"].startswith("time-varying in")]
    if tv:
        out += ["", "A time-varying delay behind the predictor: ĥ = h, the link's delay "
                "anywhere in [h, 1.2 h] at any rate (LMI (L7), see margins.md), against the "
                "smallest exact margin of the constant delays of that interval (an upper "
                "bound), in ĥ (s):", ""]
        out += table(["loop", "certified", "exact, constant delays", "certified ÷ exact"],
                     [[r["loop"], cert(r), exact(r), ratio(r)] for r in tv])
    out += ["", "Conservatism h_certified ÷ h_exact per loop (constant-delay rows with a "
            "finite exact margin):", ""]
    out += table(["loop", "no predictor", "min", "median", "rows", "never above exact"],
                 [[k, num(v["conservatism_no_predictor"], ".3f"),
                   num(v["conservatism_min"], ".3f"), num(v["conservatism_median"], ".3f"),
                   str(v["rows_bounded"]), num(v["certified_never_above_exact"])]
                  for k, v in sorted(summary.items())])
    out += ["", f"Runtime of the command that wrote this JSON: {num(data['runtime_s'], '.0f')} s "
            f"({'--quick' if data['quick'] else 'full'} run)."]
    return out


# ---------------------------------------------------------------- live fuzz


def fuzz(data: Any, where: str) -> list[str]:
    rows: list[Mapping[str, Any]] = need(data, "campaigns", where)
    out = [
        f"{num(need(data, 'count_per_campaign', where), '.0f')} structure-aware datagrams per "
        f"campaign at {num(data['rate_per_s'], '.0f')} per second, the slave's and the "
        "master's port fuzzed at once during a hover, beside an unfuzzed twin hover flown at "
        "the same time ([development.md](development.md#fuzzing-the-live-processes)). "
        "Counted: the receiver's own `rejected_by_reason`; drops: the kernel's "
        "receive-buffer drops of its socket; hover error: RMS distance of the real drone to "
        "its hover point over the fuzz window (fuzzed / twin); RSS before → after (kB).",
        "",
    ]
    out += table(
        ["campaign", "sent", "unique cases", "counted", "drops", "surprises",
         "hover error fuzzed / twin [m]", "RSS [kB]", "checks"],
        [[str(r["campaign"]), str(r["sent"]), str(r["unique_cases"]),
          str(sum(r["observed_by_reason"].values())), str(r["kernel_drops"]),
          str(sum(r["surprises"].values())),
          f"{num(r['hover_error_m'], '.2e')} / {num(r['twin_hover_error_m'], '.2e')}",
          f"{r['rss_kb_before']} → {r['rss_kb_after']}",
          "passed" if not r["failures"] else "FAILED: " + "; ".join(r["failures"])]
         for r in rows])
    reasons = sorted({k for r in rows for k in r["observed_by_reason"]})
    out += ["", "Counts per reason (PROTOCOL.md §8), as the receiver counted them "
            "(predicted by the fuzzer, where different):", ""]

    def cell(r: Mapping[str, Any], k: str) -> str:
        o, p = r["observed_by_reason"].get(k, 0), r["predicted_by_reason"].get(k, 0)
        return str(o) if o == p else f"{o} ({p})"

    out += table(["reason", *[str(r["campaign"]) for r in rows]],
                 [[f"`{k}`", *[cell(r, k) for r in rows]] for k in reasons])
    out += ["", f"Wire version {rows[0]['wire_version']}; wall time of the command "
            f"{num(data['wall_s'], '.0f')} s."]
    return out


# ---------------------------------------------------------------- the soak


def soak(data: Any, where: str) -> list[str]:
    v: Mapping[str, Any] = need(data, "verdicts", where)
    rows: list[Mapping[str, Any]] = need(data, "rows", where)
    loads = sorted(float(r["loadavg_1m"]) for r in rows)
    summ: Mapping[str, Any] = data.get("summary") or {}
    out = [
        f"{num(data.get('minutes'), '.0f')} min of the {data.get('pilot')} pilot with "
        f"`make run`'s configuration (spawned slave, `--realtime`, recording), the page "
        f"open in headless Chromium: {num(data.get('browser'))}, through the relay "
        f"`{data.get('impair')}`; a sample every {num(data.get('sample_s'), '.0f')} s, the "
        f"first {num(data.get('warmup_min'), '.0f')} min left out of the verdicts "
        f"([docs/soak.md](soak.md)). The machine's {data.get('cpus')} cores were shared "
        f"with other runs: load average (1 min) median {num(loads[len(loads) // 2], '.1f')},"
        f" from {num(loads[0], '.1f')} to {num(loads[-1], '.1f')}. All criteria passed: "
        f"{num(v.get('passed'))}.",
        "",
    ]
    out += table(["process", "RSS after warm-up [MB]", "at the end [MB]", "growth [MB]",
                  "max above start [MB]", "slope [MB/h]", "limit [MB]", "passed"],
                 [[p, num(g["start_mb"], ".1f"), num(g["end_mb"], ".1f"),
                   num(g["growth_mb"], ".1f"), num(g["max_above_start_mb"], ".1f"),
                   num(g["slope_mb_per_h"], ".2f"), num(g["limit_mb"], ".0f"),
                   num(g["passed"])] for p, g in v["rss"].items()])
    out += ["", "Loop timing, per sample (median of the second and of the last third of "
            "the samples after the warm-up; growth fails when last > second × (1 + rel) + "
            "abs):", ""]
    out += table(["series", "second third", "last third", "bound", "passed"],
                 [[k, num(t["second_third"], ".4g"), num(t["last_third"], ".4g"),
                   num(t["bound"], ".4g"), num(t["passed"])]
                  for k, t in v["timing"].items()])
    m = v["mcap"]
    out += ["", "Files after the warm-up (least-squares rate; linear: R² ≥ 0.99 and the "
            "last third's rate within 20 % of the second third's; text logs: at most "
            "their bound):", ""]
    files = [["flight log (MCAP)", num(m["rate_bytes_per_min"] / 1e3
                                       if m["rate_bytes_per_min"] is not None else None, ".1f"),
              num(m["r2"], ".5f"), num(m["passed"])]]
    files += [[k.replace("_", " "), num(t["rate_bytes_per_min"] / 1e3
                                         if t["rate_bytes_per_min"] is not None else None,
                                         ".2f"), num(t["r2"], ".5f"), num(t["passed"])]
              for k, t in v["text_logs"].items()]
    out += table(["file", "rate [kB/min]", "R²", "passed"], files)
    out += ["", "The flight (the master's summary): "
            f"error RMS {num(summ.get('rms_position_error_m'), '.3g')} m, max "
            f"{metres(summ.get('max_position_error_m'))} m; failsafe events "
            f"{num(summ.get('failsafe_events'))}; slave restarts "
            f"{num(summ.get('slave_restarts'))}; master loop overruns "
            f"{num(summ.get('loop_overruns'))}, p99 period "
            f"{ms(summ.get('loop_period_ms_p99'))} ms; slave overruns "
            f"{num(summ.get('slave_overruns'))}; down-link loss "
            f"{num(summ.get('link_loss_ratio_down'), '.3f')}."]
    return out


def playout(data: Any, where: str) -> list[str]:
    rows: list[Mapping[str, Any]] = need(data, "rows", where)
    lead = data.get("lead")
    out = [
        f"The scripted square for {num(need(data, 'duration_s', where), '.0f')} s per flight, "
        f"one flight at a time, through the relay, the lead "
        f"{'as configured' if lead is None else lead}; rms_m (real against virtual at the "
        "same instant) and the references the slave could not use, for each playout of "
        "`[link] playout` ([design.md §9](design.md#9-delay-on-the-live-link)): none "
        "(`off`), the completeness-first buffer (`on`) and the timeline (`timeline`). "
        f"{len(rows)} flights; FS marks a failsafe.",
        "",
    ]
    return out + str(need(data, "table", where)).splitlines()


# ---------------------------------------------------------------- the page


@dataclass(frozen=True)
class Source:
    """One committed measurement JSON and how to render it."""

    path: str
    title: str
    command: str
    render: Callable[[Any, str], list[str]]
    figures: str = ""      # a glob under figures/: the images the same command writes


SOURCES: tuple[Source, ...] = (
    Source("figures/chapter4_metrics.json", "Chapter 4: input delay and predictors, offline",
           "`make figures` (`python -m lab.experiments --out figures`)", chapter4,
           "fig4_*.png"),
    Source("figures/delay_margins.json", "Delay margins, offline",
           "`make figures` (`python -m lab.experiments --out figures`)", delay_margins,
           "delay_margins.png"),
    Source("figures/compensation.json", "Delay compensation on the live link",
           "`make compensation` (`python -m lab.delay_margin`; runs joined with "
           "`python -m lab.delay_margin --merge A.json B.json --out figures/compensation.json`)",
           compensation, "compensation.png"),
    Source("figures/margins_lmi.json", "Certified delay margins (LMI)",
           "`make margins-lmi` (`python -m lab.margins_lmi --out figures/margins_lmi.json "
           "--figures figures`)", margins_lmi, "margins_lmi_*.png"),
    Source("figures/fuzz.json", "Live fuzz campaigns",
           "`make fuzz ARGS=\"--out figures/fuzz.json\"` "
           "(`python -m tests.support.fuzz_campaign`)", fuzz),
    Source("figures/playout.json", "Playout against jitter on the live link",
           "`make playout` (`python -m lab.playout --out build/playout.json --lead on "
           "--duration 25`, copied with its figure into `figures/`)", playout, "playout.png"),
    Source("figures/soak.json", "The soak: an hour of flight",
           "`make soak` (`python -m lab.soak --minutes 60 --out build/soak.json`, copied "
           "with its figure into `figures/`)", soak, "soak.png"),
)


def figure_links(root: Path, pattern: str) -> list[str]:
    """The committed images of one measurement: one inline, the rest as links, by name."""
    files = sorted(p.name for p in (root / "figures").glob(pattern)) if pattern else []
    if not files:
        return []
    if len(files) == 1:
        return ["", f"![{files[0]}](../figures/{files[0]})"]
    return ["", "Figures: " + " · ".join(f"[{Path(f).stem}](../figures/{f})" for f in files)
            + "."]


# Measurements whose JSON lands in build/ (not committed): measured on your machine.
UNCOMMITTED: tuple[tuple[str, str, str], ...] = (
    ("`make bench`", "`build/bench.json`", "simulator steps per second, numba and numpy, and "
     "the RotorPy comparison"),
    ("`make bench-page`, `make bench-page-real`", "`build/ui_bench.json`, "
     "`build/ui_bench_real.json`", "the operator page's cost to the master and slave loops"),
    ("`make envelope`", "`build/envelope.json`", "1000 seeded beginner pilots, delay 0 and "
     "250 ms (the histogram figures/envelope.png is committed)"),
    ("`flock /tmp/quadtele-flight.lock python -m pytest tests/robustness`",
     "`build/robustness.json` (`python -m tests.support.robustness_table` prints it as a table)",
     "the robustness flights: delay, loss, outages, corrupted, forged and replayed datagrams, "
     "floods"),
    ("`python -m master --headless --pilot square --spawn-slave --duration 45 --summary FILE`",
     "the summary FILE", "one loopback flight: errors, loop rates, RTT, bytes per second"),
)


def render(root: Path = ROOT) -> str:
    """The whole page, as text; the same JSON always gives the same bytes."""
    known = {s.path for s in SOURCES}
    unknown = sorted(str(p.relative_to(root)) for p in (root / "figures").glob("*.json")
                     if str(p.relative_to(root)) not in known)
    if unknown:
        raise ValueError(f"no renderer for {', '.join(unknown)}: add a Source to SOURCES in "
                         "lab/results.py (or move the file out of figures/)")
    lines = [
        "# Results",
        "",
        f"Generated by `make docs` (`{GENERATOR}`) from the JSON files the measurements "
        "commit under `figures/`. Do not edit by hand: re-run the measurement named under "
        "each table, commit its JSON, then `make docs`. `tests/docs/test_results_doc.py` "
        "fails when this page is stale.",
        "",
    ]
    for s in SOURCES:
        data = json.loads((root / s.path).read_text(encoding="utf-8"))
        lines += [f"## {s.title}", "", f"From `{s.path}`, written by {s.command}.", ""]
        lines += s.render(data, s.path)
        lines += figure_links(root, s.figures)
        lines.append("")
    lines += ["## Not on this page", "",
              "These measurements write their JSON under `build/`, which is not committed, so "
              "their figures depend on the machine that runs them; run the command to see them.",
              ""]
    lines += table(["command", "writes", "what"], UNCOMMITTED)
    return "\n".join(lines).rstrip("\n") + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.results", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "results.md")
    ap.add_argument("--root", type=Path, default=ROOT, help="repository root (figures/ inside)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        text = render(args.root)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        log.error("lab.results: %s", exc)
        return 1
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    log.info("wrote %s (%d lines)", args.out, text.count("\n"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
