"""Where a campaign's runs fly: in this process, on a local process pool (spawned workers, twice as
many runs in flight as workers) or on Dask (an existing scheduler or a LocalCluster); with the progress
bar. A run's result depends only on (spec, seed, run index), so every executor gives the same records."""

from __future__ import annotations

import functools
import signal
import sys
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

from sitl.campaign.options import CampaignError, CampaignOptions
from sitl.campaign.run import RunTask

FAST_BATCH_RUNS = 20  # runs per pool or Dask task on the fast engine (one run is ~20 ms of kernel)


def raise_interrupt(signum: int, frame: object) -> None:
    # KeyboardInterrupt (not an Exception): a flight's own error handling must not swallow it
    raise KeyboardInterrupt


def worker_init() -> None:
    # the parent alone answers Ctrl-C / SIGTERM (it stops the pool and keeps the file whole)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def fly_batch(fly: Callable[[RunTask], list[dict[str, Any]]], tasks: list[RunTask]) -> list[list[dict[str, Any]]]:
    """One pool or Dask task: several runs in a row (a worker's kernels and files stay warm)."""
    return [fly(t) for t in tasks]


def batches(tasks: list[RunTask]) -> list[list[RunTask]]:
    """Runs per pool or Dask task: ``FAST_BATCH_RUNS`` on the fast engine, one on the scalar one
    (a scalar run is seconds long, and one run per task keeps the progress bar live)."""
    size = FAST_BATCH_RUNS if tasks and tasks[0].engine == "fast" else 1
    return [tasks[i:i + size] for i in range(0, len(tasks), size)]


def execute(tasks: list[RunTask], fly: Callable[[RunTask], list[dict[str, Any]]],
             opts: CampaignOptions) -> Iterator[list[dict[str, Any]]]:
    if not tasks:
        return
    if opts.dask is not None:
        yield from _execute_dask(batches(tasks), fly, opts)
    elif opts.workers <= 1:
        for t in tasks:
            yield fly(t)
    else:
        yield from _execute_pool(batches(tasks), fly, opts.workers)


def _execute_pool(tasks: list[list[RunTask]], fly: Callable[[RunTask], list[dict[str, Any]]],
                  workers: int) -> Iterator[list[dict[str, Any]]]:
    import multiprocessing

    # spawn: a fork of a process with threads (tqdm's monitor, a Dask client) can deadlock
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                             initializer=worker_init)
    pending: set[Future[list[list[dict[str, Any]]]]] = set()
    queue = iter(tasks)
    try:
        for t in queue:  # keep twice as many in flight as workers: the rest waits in the parent
            pending.add(ex.submit(fly_batch, fly, t))
            if len(pending) >= 2 * workers:
                break
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in finished:
                yield from f.result()
                nxt = next(queue, None)
                if nxt is not None:
                    pending.add(ex.submit(fly_batch, fly, nxt))
    except BaseException:
        for f in pending:
            f.cancel()
        for p in list(getattr(ex, "_processes", {}).values()):
            p.terminate()
        ex.shutdown(wait=True, cancel_futures=True)
        raise
    ex.shutdown(wait=True)


def _execute_dask(tasks: list[list[RunTask]], fly: Callable[[RunTask], list[dict[str, Any]]],
                  opts: CampaignOptions) -> Iterator[list[dict[str, Any]]]:
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise CampaignError("--dask needs Dask distributed: pip install -e '.[campaign]' "
                            "(or pip install 'dask[distributed]')") from None
    cluster = None
    if opts.dask == "local":
        cluster = LocalCluster(n_workers=max(1, opts.workers), threads_per_worker=1, processes=True,
                               dashboard_address=None, host="127.0.0.1")
        client = Client(cluster)
    else:
        client = Client(opts.dask, timeout=30)
    try:
        futures = client.map(functools.partial(fly_batch, fly), tasks, pure=False)
        for f in as_completed(futures):
            yield from f.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


class Progress:
    """A tqdm bar on stderr: runs done, runs/s, ETA and survival so far per controller."""

    def __init__(self, total: int, quiet: bool) -> None:
        self.bar = None
        self.alive: dict[str, list[int]] = {}
        if not quiet and total:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="run", file=sys.stderr, dynamic_ncols=True)

    def update(self, recs: list[dict[str, Any]]) -> None:
        for r in recs:
            a = self.alive.setdefault(r["controller"], [0, 0])
            if r.get("feasible"):
                a[0] += bool(r.get("survived"))
                a[1] += 1
        if self.bar is not None:
            self.bar.set_postfix_str(" ".join(f"{k} {v[0]}/{v[1]}" for k, v in self.alive.items()), refresh=False)
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def executor_name(opts: CampaignOptions) -> str:
    if opts.dask is not None:
        return f"dask:{opts.dask}"
    return "inprocess" if opts.workers <= 1 else "pool"
