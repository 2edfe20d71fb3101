"""Structure-aware fuzz of a flying slave and of its master (issue 22), the short run.

The hovering pair (the master's ``--spawn-slave``, no key) gets 50,000 datagrams on each
port, 4,000 a second, from :mod:`lab.netlab.fuzz` — valid messages of the codec's own
encoder with one field, the framing or the session broken, and the byte-level flooder's
random and mutated datagrams — while an unfuzzed twin hovers at the same time
(tests.support.pairs), so both fly under the same load. The checks are
:func:`tests.support.fuzz_campaign.check_row`'s: every datagram counted under the one
reason predicted for it (less the kernel's receive drops), nothing accepted but the
genuine peer's datagrams, no crash, no failsafe, RSS growth under 20 MB, and the hover
error within 10 % of the twin's.
``make fuzz`` runs the four nightly-size campaigns (200,000 each, with and without a key,
8,000 a second).

Beside make test's idle lane it failed in CI at both rates: at 8,000 a second the slave's
loop overran on nearly every tick of the fuzz window (5,950 overruns), its kernel dropped
10.7 % of the datagrams (the master's 16.3 %), genuine references among them, and the
slave held twice for link loss; at 4,000, the master kept 40 of its 100 Hz, the drops
were 11.7 and 20.2 %, and the slave held five times. So it is marked ``alone``: make test
runs it last, once the idle lane has finished, and at half the nightly rate. The short
run checks the accounting; the load is ``make fuzz``'s.

This replaces the 100,000-datagram flood flight of test_hostile_datagrams.py (g) in the
same wall time: the twin flies beside it. Alone, at this rate: 0 kernel drops at either
end, every reason exactly as predicted, no failsafe.
"""

from __future__ import annotations

import json

import pytest

from tests.support.fuzz_campaign import campaign_rows, check_row, fly_pair
from tests.support.robustness import flight_row, record_row

pytestmark = [pytest.mark.slow, pytest.mark.alone]  # make test: last, alone

COUNT = 50_000  # per port, at RATE per second: 12.5 s
RATE = 4_000.0
NAME = "test_fuzzed_flying_slave_and_master_use_nothing_and_count_every_datagram"


@pytest.fixture(scope="module")
def pair(request, tmp_path_factory):
    return fly_pair(request, tmp_path_factory, NAME, key=None, count=COUNT, seed=41,
                    rate=RATE)


def test_fuzzed_flying_slave_and_master_use_nothing_and_count_every_datagram(pair):
    fz, twin = pair.take(f"{NAME}/fuzzed"), pair.take(f"{NAME}/twin")
    rows = campaign_rows(fz, twin, keyed=False, count=COUNT)
    failures = []
    for r in rows:
        bad = check_row(r)
        failures += bad
        print(f"\n(g) fuzz {r['campaign']}: sent {r['sent']} ({r['unique_cases']} unique, wire "
              f"v{r['wire_version']}) in {r['fuzz_s']} s; kernel drops {r['kernel_drops']}; "
              f"counted {json.dumps(r['observed_by_reason'])}; predicted "
              f"{json.dumps(r['predicted_by_reason'])}; RSS kB {r['rss_kb_before']} -> "
              f"{r['rss_kb_after']}; hover error {r['hover_error_m']:.6f} m, twin "
              f"{r['twin_hover_error_m']:.6f} m; {bad or 'ok'}")
    by_end = {r["target"]: r for r in rows}
    record_row(flight_row(
        "g_fuzz_50k_per_port", f"none (hover); {COUNT:,} structure-aware fuzz datagrams "
        f"per port at {RATE:,.0f}/s", fz, fuzz_sent={e: r["sent"] for e, r in by_end.items()},
        fuzz_counted_by_reason={e: r["observed_by_reason"] for e, r in by_end.items()},
        kernel_drops={e: r["kernel_drops"] for e, r in by_end.items()},
        rss_kb_before={e: r["rss_kb_before"] for e, r in by_end.items()},
        rss_kb_after={e: r["rss_kb_after"] for e, r in by_end.items()},
        rss_growth_kb={e: r["rss_kb_after"] - r["rss_kb_before"] for e, r in by_end.items()},
        hover_error_m=rows[0]["hover_error_m"], twin_hover_error_m=rows[0]["twin_hover_error_m"],
        twin_wall_s=rows[0]["twin_wall_s"]))
    assert not failures, failures
