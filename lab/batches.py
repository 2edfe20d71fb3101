"""Batches of pilots flown in worker processes, with a progress bar, and nothing left
behind: a batch that fails, or a worker that dies, ends the sweep at once with the
reason, and every worker is gone when :func:`fly_batches` returns or raises.

Why not :class:`multiprocessing.Pool`: its ``terminate()`` sends SIGTERM and then joins
each worker. A worker still flying a batch that does not die on SIGTERM (a handler
inherited through ``fork``: the slave's and the master's stop flags are such handlers,
and a test process may have run either) is joined for ever. CI saw the envelope sweep's
test wait 300 s in ``Pool.join`` (the loop over the batches had ended early, so a
worker was still flying; what ended it was in the part of the output that was cut).
:mod:`concurrent.futures` cannot kill its workers before Python 3.14. So each worker
here is a forked :class:`multiprocessing.Process` that resets SIGTERM to its default,
ignores SIGINT (Ctrl-C is the parent's) and reports each batch's progress, rows or
traceback on its own pipe. The parent hands out the batches, so it knows which one a
dead worker was flying; at the end it sends each worker None and kills any still there
after a grace time (SIGKILL cannot be caught).
"""

from __future__ import annotations

import functools
import logging
import signal
import traceback
from collections.abc import Callable, Sequence
from typing import Any

log = logging.getLogger(__name__)

FlyBatch = Callable[[Any, Any, Sequence[int], "Callable[[float], None] | None"],
                    list[dict[str, Any]]]
"""``fly(plant, cfg, seeds, progress)``: one batch of pilots, one row per (pilot, delay)."""

#: how long a worker has to leave after its sentinel before it is killed
GRACE_S = 5.0
#: how long the parent waits for a message or an exit before it looks again
POLL_S = 0.5


class BatchError(RuntimeError):
    """A batch failed in its worker, or a worker died: the sweep stops, with why."""


def _progress_bar(total: int, show: bool, desc: str) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, unit="flight", desc=desc, disable=not show,
                dynamic_ncols=True, bar_format="{l_bar}{bar}| {n:.0f}/{total} "
                "[{elapsed}<{remaining}{postfix}]")


def _seeds_text(seeds: Sequence[int]) -> str:
    return f"seeds {seeds[0]}..{seeds[-1]}" if len(seeds) > 1 else f"seed {seeds[0]}"


def _exit_text(code: int | None) -> str:
    if code is None:
        return "still running"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def _worker(conn: Any, fly: FlyBatch, plant: Any, cfg: Any, batches: list[list[int]]
            ) -> None:
    """A worker process: fly each batch index that ``conn`` brings until None; every
    progress, the rows or the traceback go back on ``conn``."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM})
    while (i := conn.recv()) is not None:
        def progress(frac: float, i: int = i) -> None:
            conn.send(("progress", i, frac))

        try:
            rows = fly(plant, cfg, batches[i], progress)
        except BaseException:  # any failure, even SystemExit, goes back to the parent
            conn.send(("error", i, traceback.format_exc()))
            return
        conn.send(("done", i, rows))


def fly_batches(fly: FlyBatch, plant: Any, cfg: Any, *, show_progress: bool = True,
                workers: int = 1, desc: str = "envelope sweep", ok_key: str = "inside"
                ) -> list[dict[str, Any]]:
    """Every batch of ``cfg.batch`` pilots of ``cfg.seeds`` flown by ``fly``, with a
    progress bar in flights (``ok_key``: the row's flag counted in the bar); the rows in
    seed order.

    ``workers`` > 1 flies the batches in that many forked processes, each on the serial
    kernels: on a 2-core machine shared with other work this is several times faster
    than numba's threads (measured: the prange kernels spend most of their time waiting
    for each other when the cores are busy). Raises :class:`BatchError` with the
    worker's traceback when a batch fails, or the exit reason when a worker dies.
    """
    seeds = list(cfg.seeds)
    batches = [seeds[i:i + cfg.batch] for i in range(0, len(seeds), cfg.batch)]
    sizes = [len(b) * len(cfg.delays_s) for b in batches]
    done = [0.0] * len(batches)
    results: list[list[dict[str, Any]] | None] = [None] * len(batches)
    workers = max(1, min(int(workers), len(batches)))
    bar = _progress_bar(sum(sizes), show_progress, desc)

    def advance(i: int, frac: float) -> None:
        step = frac * sizes[i] - done[i]
        if step > 0:
            done[i] += step
            bar.update(step)

    def finished(i: int, out: list[dict[str, Any]]) -> None:
        advance(i, 1.0)
        results[i] = out
        flown = [r for res in results if res is not None for r in res]
        bar.set_postfix({ok_key: f"{sum(r[ok_key] for r in flown)}/{len(flown)}"})

    try:
        if workers == 1:
            for i, b in enumerate(batches):
                finished(i, fly(plant, cfg, b, functools.partial(advance, i)))
        else:
            _fly_in_workers(fly, plant, cfg, batches, workers, advance, finished)
    finally:
        bar.close()
    return [r for res in results if res is not None for r in res]


def _fly_in_workers(fly: FlyBatch, plant: Any, cfg: Any, batches: list[list[int]],
                    workers: int, advance: Callable[[int, float], None],
                    finished: Callable[[int, list[dict[str, Any]]], None]) -> None:
    """The batches over ``workers`` forked processes, one pipe each: the parent hands
    out the batches, so it always knows which one a worker that dies was flying."""
    import multiprocessing as mp
    from multiprocessing.connection import wait

    ctx = mp.get_context("fork")  # the plant and ``fly`` are inherited, not pickled
    pipes = [ctx.Pipe() for _ in range(workers)]
    procs = [ctx.Process(target=_worker, args=(child, fly, plant, cfg, batches),
                         name=f"batch-worker-{w}", daemon=True)
             for w, (_, child) in enumerate(pipes)]
    conns = [parent for parent, _ in pipes]
    flying: dict[int, int] = {}  # worker → the batch it flies
    todo = list(range(len(batches)))[::-1]
    clean = False

    def hand_out(w: int) -> None:
        if todo:
            flying[w] = todo.pop()
            conns[w].send(flying[w])
        else:
            conns[w].send(None)

    try:
        for w, p in enumerate(procs):
            p.start()
            pipes[w][1].close()  # the child's end lives in the child only
            hand_out(w)
        while flying:
            ready = wait([conns[w] for w in flying] + [procs[w].sentinel for w in flying],
                         timeout=POLL_S)
            for w in list(flying):
                conn = conns[w]
                try:
                    while conn.poll():
                        kind, i, payload = conn.recv()
                        if kind == "progress":
                            advance(i, payload)
                        elif kind == "done":
                            finished(i, payload)
                            del flying[w]
                            hand_out(w)
                            break
                        else:
                            raise BatchError(f"batch {i} ({_seeds_text(batches[i])}) failed "
                                             f"in worker {w}:\n{payload}")
                except EOFError:
                    pass  # its end closed: it died; judged below by its exit code
                if w in flying and procs[w].sentinel in ready and not conn.poll():
                    procs[w].join(GRACE_S)
                    i = flying[w]
                    raise BatchError(f"worker {w} died flying batch {i} "
                                     f"({_seeds_text(batches[i])}): "
                                     f"{_exit_text(procs[w].exitcode)}")
        clean = True
    finally:
        for p in procs:
            if p.pid is not None:
                p.join(GRACE_S if clean else 0.0)
        for p in procs:
            if p.is_alive():
                if clean:
                    log.warning("%s did not leave after its last batch: killed", p.name)
                p.kill()
                p.join()
        for c in conns:
            c.close()
