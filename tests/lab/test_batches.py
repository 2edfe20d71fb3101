"""lab.batches.fly_batches: batches of pilots in worker processes. A failing batch or a
dying worker ends the sweep at once with its reason, whatever SIGTERM handler the
parent has (the CI hang: a worker that inherited a stop flag was joined for ever), and
no worker is left behind."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
from collections.abc import Callable, Iterator, Sequence
from types import SimpleNamespace
from typing import Any

import pytest

from lab.batches import BatchError, fly_batches


def _cfg(pilots: int, batch: int) -> SimpleNamespace:
    return SimpleNamespace(seeds=list(range(100, 100 + pilots)), batch=batch,
                           delays_s=[0.0, 0.25])


def fly_rows(plant: Any, cfg: Any, seeds: Sequence[int],
             progress: Callable[[float], None] | None) -> list[dict[str, Any]]:
    rows = []
    for k, s in enumerate(seeds):
        for d in cfg.delays_s:
            rows.append({"seed": s, "delay_s": d, "inside": s % 3 != 0, "pid": os.getpid()})
        if progress is not None:
            progress((k + 1) / len(seeds))
        time.sleep(0.01 * (len(seeds) - k))  # batches end out of order
    return rows


def fly_failing(plant: Any, cfg: Any, seeds: Sequence[int],
                progress: Callable[[float], None] | None) -> list[dict[str, Any]]:
    if seeds[0] == 104:
        raise ValueError("pilot 104 flew into a NaN")
    time.sleep(3.0)  # the other worker is still flying when the first fails
    return fly_rows(plant, cfg, seeds, progress)


def fly_dying(plant: Any, cfg: Any, seeds: Sequence[int],
              progress: Callable[[float], None] | None) -> list[dict[str, Any]]:
    if seeds[0] == 104:
        os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(3.0)
    return fly_rows(plant, cfg, seeds, progress)


@pytest.fixture
def stubborn_parent() -> Iterator[None]:
    """The parent as a test process that ran the slave's main: SIGTERM only sets a flag."""
    old = signal.signal(signal.SIGTERM, lambda *_: None)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_the_rows_come_in_seed_order_and_the_bar_counts_every_flight(
        workers: int, monkeypatch: pytest.MonkeyPatch) -> None:
    import lab.batches as batches

    class Bar:
        def __init__(self, total: int) -> None:
            self.total, self.n, self.closed = total, 0.0, False
            self.postfix: dict[str, str] = {}

        def update(self, step: float) -> None:
            self.n += step

        def set_postfix(self, postfix: dict[str, str]) -> None:
            self.postfix = postfix

        def close(self) -> None:
            self.closed = True

    bars: list[Bar] = []

    def spy(total: int, show: bool, desc: str) -> Bar:
        bars.append(Bar(total))
        return bars[-1]

    monkeypatch.setattr(batches, "_progress_bar", spy)
    rows = fly_batches(fly_rows, None, _cfg(10, 3), show_progress=False, workers=workers)
    assert [(r["seed"], r["delay_s"]) for r in rows] == \
        [(s, d) for s in range(100, 110) for d in (0.0, 0.25)]
    assert bars[0].n == pytest.approx(20) and bars[0].total == 20 and bars[0].closed
    assert bars[0].postfix == {"inside": "14/20"}  # not seeds 102, 105, 108
    pids = {r["pid"] for r in rows}
    if workers == 1:
        assert pids == {os.getpid()}
    else:
        assert os.getpid() not in pids and 1 <= len(pids) <= workers
    assert not mp.active_children()


@pytest.mark.timeout(60)
def test_a_failing_batch_stops_the_sweep_with_its_traceback_though_sigterm_is_handled(
        stubborn_parent: None) -> None:
    t0 = time.monotonic()
    with pytest.raises(BatchError) as err:
        fly_batches(fly_failing, None, _cfg(8, 4), show_progress=False, workers=2)
    took = time.monotonic() - t0
    text = str(err.value)
    assert "batch 1 (seeds 104..107) failed in worker" in text, text
    assert "ValueError: pilot 104 flew into a NaN" in text and "fly_failing" in text, text
    assert took < 2.5, f"the sweep waited {took:.1f} s for the other worker's batch"
    assert not mp.active_children(), "a worker was left behind"


@pytest.mark.timeout(60)
def test_a_worker_that_dies_is_named_with_its_batch_and_signal(stubborn_parent: None
                                                               ) -> None:
    with pytest.raises(BatchError, match=r"worker \d died flying batch 1 \(seeds 104..107\)"
                                         r": killed by SIGKILL"):
        fly_batches(fly_dying, None, _cfg(8, 4), show_progress=False, workers=2)
    assert not mp.active_children(), "a worker was left behind"


def test_in_one_process_a_failing_batch_raises_its_own_exception() -> None:
    def fly(plant: Any, cfg: Any, seeds: Sequence[int], progress: Any) -> list[dict]:
        raise ValueError(f"pilot {seeds[0]} flew into a NaN")

    with pytest.raises(ValueError, match="pilot 100"):
        fly_batches(fly, None, _cfg(8, 4), show_progress=False, workers=1)
