"""benchmarks/sim.py: the CLI runs and writes its JSON (numbers are reported, never asserted)."""

from __future__ import annotations

import json
from pathlib import Path

from benchmarks import sim as bench


def test_bench_quick_writes_the_issue_2_keys(tmp_path: Path, capsys) -> None:
    out = tmp_path / "bench.json"
    assert bench.main(["--quick", "--repeats", "1", "--no-compile", "--no-rotorpy",
                       "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    for key in ("sim_single_steps_per_s", "sim_batched_drone_steps_per_s",
                "sim_single_steps_per_s_numpy", "sim_batched_drone_steps_per_s_numpy"):
        assert res[key] > 0
    assert {"cpu_count", "numpy", "numba"} <= set(res["machine"])
    assert "drone-steps/s" in capsys.readouterr().out
