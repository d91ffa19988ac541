"""Running a campaign into a directory: tasks, executors, the append-only ``runs.jsonl``, resume.

* ``DIR/campaign.json`` says what the directory holds (spec hash, seed, path, transport); a different
  campaign in the same directory is refused. More runs of the same campaign extend it.
* ``DIR/runs.jsonl``: one JSON object per (run, controller), appended by this process only, each run's
  records in one ``write`` followed by ``fsync``, so a kill at any moment leaves whole lines (a torn
  last line, which only a power cut could leave, is cut off on the next start).
* Re-running skips every (run, controller) already recorded; Ctrl-C or SIGTERM stops the workers and
  leaves the file as it is.
* Executors: in this process (``--workers 1``), a local process pool, or Dask (an existing scheduler
  or a ``LocalCluster``). A run's result depends only on (spec, seed, run index), so they all agree
  bit for bit (tests).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sitl.campaign.run import RunTask, cached_gains, run_task
from sitl.campaign.spec import CampaignSpec


class CampaignError(RuntimeError):
    """A campaign that cannot run as asked (a different campaign in the directory, a missing extra)."""


@dataclass(frozen=True)
class CampaignOptions:
    runs: int
    seed: int
    path: str
    transport: str = "inprocess"
    workers: int = 1
    dask: str | None = None  # scheduler address, or "local"
    quiet: bool = False
    estimator: str | None = None  # None: the spec's
    engine: str = "auto"  # "fast": sitl.fast's compiled kernels, "scalar": CPython, "auto": fast where it can fly
    controllers: tuple[str, ...] | None = None  # a subset of the spec's, by name (None: all)


# what a run into a directory measured about itself; `report` keeps them from the last run
SPEED_KEYS = ("wall_s", "runs_flown", "runs_per_s", "vehicle_steps_per_s", "workers", "executor", "engine")
FAST_PATHS = ("torque", "rates")  # what sitl.fast flies
# runs.jsonl reaches the disk at least this often [s]: an interrupt or a crash loses at most
# the runs of the last second, which resuming flies again
FSYNC_EVERY_S = 1.0
FAST_BATCH_RUNS = 20  # runs per pool or Dask task on the fast engine (one run is ~20 ms of kernel)


def check_options(spec: CampaignSpec, opts: CampaignOptions) -> None:
    """Refuse, before anything flies, what a path or transport cannot do."""
    if opts.path == "rates" and spec.fault_model != "rotor":
        raise CampaignError(f"{spec.source}: the rates path needs fault_model = 'rotor' (PX4's mixer drives rotors; "
                            "the paper's Eq. 8 model acts on U1..U4, which only the torque path has)")
    if opts.transport == "mavlink" and opts.path != "rates":
        raise CampaignError("--transport mavlink confirms the rates path (--path rates): the companion's torque "
                            "output runs at 250 Hz, not at the in-process torque path's 1 kHz")
    if opts.engine not in ("scalar", "fast", "auto"):
        raise CampaignError(f"engine must be scalar, fast or auto, got {opts.engine!r}")
    engine_for(spec, opts)
    selected_controllers(spec, opts)


def engine_for(spec: CampaignSpec, opts: CampaignOptions) -> str:
    """The engine the runs fly: "scalar" or "fast"; a CampaignError for a fast engine asked where it
    cannot fly (with what to install when numba is missing). "auto" is fast wherever it can be."""
    from companion import jit

    reason = None
    if spec.fault_model != "rotor":
        reason = "the paper's fault model (Eq. 8 on U1..U4) flies on the scalar engine only"
    elif opts.transport != "inprocess":
        reason = "--transport mavlink flies the real processes"
    elif opts.path not in FAST_PATHS:
        reason = f"the {opts.path} path is not compiled yet (fast paths: {', '.join(FAST_PATHS)})"
    elif not (opts.estimator or spec.estimator).startswith("box_ls"):
        reason = "the fast engine carries the box_ls estimators (--estimator box_ls_track or box_ls)"
    elif not jit.available():
        reason = (f"numba is disabled ({jit.DISABLE_ENV})" if jit.disabled()
                  else f"the fast engine needs numba: {jit.INSTALL_HINT}")
    if opts.engine == "fast" and reason is not None:
        raise CampaignError(f"--engine fast: {reason}")
    return "fast" if opts.engine != "scalar" and reason is None else "scalar"


def identity(spec: CampaignSpec, opts: CampaignOptions) -> dict[str, Any]:
    ident = {"campaign": spec.name, "spec": spec.source, "spec_sha256": spec.sha256, "seed": opts.seed,
             "path": opts.path, "transport": opts.transport, "fault_model": spec.fault_model,
             "estimator": opts.estimator or spec.estimator}
    if spec.fault_model == "paper":  # what the report's "paper's targets" measure against
        ident["paper_reductions_pct"] = paper_reductions_pct(spec)
    return ident


def paper_reductions_pct(spec: CampaignSpec) -> dict[str, dict[str, list[float]]]:
    """The paper's FTC reductions against the PID per scenario of the spec (its files' ``[paper] ftc``)."""
    from sitl.scenario import load_scenario

    out = {}
    for p in spec.scenarios:
        ftc = load_scenario(p).paper_reduction_vs_pid_pct.get("ftc")
        if ftc:
            out[p.stem] = {"rmse": list(ftc["rmse"]), "mae": list(ftc["mae"])}
    return out


def open_dir(out: Path, spec: CampaignSpec, opts: CampaignOptions) -> None:
    """Create DIR, or check that it holds this campaign."""
    out.mkdir(parents=True, exist_ok=True)
    ident = identity(spec, opts)
    marker = out / "campaign.json"
    if marker.exists():
        old = json.loads(marker.read_text())
        diff = [k for k in ("spec_sha256", "seed", "path", "transport", "estimator")
                if old.get(k, "rls") != ident[k]]  # directories from before the key flew rls
        if diff:
            what = ", ".join(f"{k}: {old.get(k)!r} here, {ident[k]!r} asked" for k in diff)
            raise CampaignError(f"{out} holds another campaign ({what}); use another --out directory")
    else:
        _atomic_write(marker, json.dumps(ident, indent=1) + "\n")


def read_records(path: Path, repair: bool = False) -> list[dict[str, Any]]:
    """The whole records of ``runs.jsonl``; with ``repair``, a torn last line is cut off the file."""
    if not path.exists():
        return []
    data = path.read_bytes()
    out = []
    good = 0
    for line in data.splitlines(keepends=True):
        if not line.endswith(b"\n"):
            break
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            break
        good += len(line)
    if repair and good < len(data):
        with path.open("r+b") as fh:
            fh.truncate(good)
    return out


def selected_controllers(spec: CampaignSpec, opts: CampaignOptions) -> list[str]:
    """The gain files to fly: the spec's for the path, or the ones ``opts.controllers`` names."""
    controllers = [str(p) for p in spec.controllers_for(opts.path)]
    if opts.controllers is None:
        return controllers
    names = {cached_gains(c).name: c for c in controllers}
    unknown = [n for n in opts.controllers if n not in names]
    if unknown:
        raise CampaignError(f"--controllers: {', '.join(unknown)} not in {spec.source}'s {opts.path}-path "
                            f"controllers ({', '.join(names)})")
    return [names[n] for n in opts.controllers]


def tasks_to_fly(spec: CampaignSpec, opts: CampaignOptions, done: set[tuple[int, str]]) -> list[RunTask]:
    """One task per run that still misses a controller, with only the missing controllers."""
    controllers = selected_controllers(spec, opts)
    names = {c: cached_gains(c).name for c in controllers}
    tasks = []
    engine = engine_for(spec, opts)
    sample_spec = dataclasses.replace(spec, seed=opts.seed)  # --seed overrides the spec's
    for run in range(opts.runs):
        missing = tuple(c for c in controllers if (run, names[c]) not in done)
        if not missing:
            continue
        cond = sample_spec.sample(run)
        tasks.append(RunTask(run, cond, str(spec.scenario_path(cond)), str(spec.vehicle), missing, spec.fault_model,
                             opts.path, spec.duration_s, spec.ground_clearance_m, spec.controller_vehicle,
                             opts.seed, opts.estimator or spec.estimator, engine))
    return tasks


def _raise_interrupt(signum: int, frame: object) -> None:
    # KeyboardInterrupt (not an Exception): a flight's own error handling must not swallow it
    raise KeyboardInterrupt


def _worker_init() -> None:
    # the parent alone answers Ctrl-C / SIGTERM (it stops the pool and keeps the file whole)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def run_campaign(spec: CampaignSpec, out: Path, opts: CampaignOptions,
                 fly: Callable[[RunTask], list[dict[str, Any]]] | None = None) -> dict[str, Any]:
    """Fly what is missing from DIR and rewrite ``summary.json``; returns the summary. Raises
    KeyboardInterrupt (after the file is left whole) when interrupted."""
    from sitl.campaign.stats import summarize

    check_options(spec, opts)
    open_dir(out, spec, opts)
    jsonl = out / "runs.jsonl"
    done = {(r["run"], r["controller"]) for r in read_records(jsonl, repair=True)}
    tasks = tasks_to_fly(spec, opts, done)
    fly = fly or _flyer(opts)
    t0 = time.perf_counter()
    steps = 0
    old = (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM))
    signal.signal(signal.SIGINT, _raise_interrupt)
    signal.signal(signal.SIGTERM, _raise_interrupt)
    fd = os.open(jsonl, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    progress = Progress(len(tasks), opts.quiet)
    synced = time.monotonic()
    try:
        for recs in _execute(tasks, fly, opts):
            os.write(fd, "".join(json.dumps(r, sort_keys=True) + "\n" for r in recs).encode())
            if time.monotonic() - synced >= FSYNC_EVERY_S:  # a run is ~15 ms on the fast engine
                os.fsync(fd)
                synced = time.monotonic()
            steps += sum(int(r.get("steps", 0)) for r in recs)
            progress.update(recs)
    finally:
        os.fsync(fd)
        os.close(fd)
        progress.close()
        signal.signal(signal.SIGINT, old[0])
        signal.signal(signal.SIGTERM, old[1])
    wall = time.perf_counter() - t0
    speed = {"wall_s": round(wall, 3), "runs_flown": len(tasks),
             "runs_per_s": round(len(tasks) / wall, 3) if tasks and wall > 0 else None,
             "vehicle_steps_per_s": round(steps / wall) if tasks and wall > 0 else None,
             "workers": 1 if opts.dask is None and opts.workers <= 1 else opts.workers,
             "executor": _executor_name(opts), "engine": engine_for(spec, opts)}
    summary = summarize(read_records(jsonl), identity(spec, opts), speed)
    write_summary(out, summary)
    return summary


def write_summary(out: Path, summary: dict[str, Any]) -> None:
    _atomic_write(out / "summary.json", json.dumps(summary, indent=1) + "\n")


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    with tmp.open("w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _executor_name(opts: CampaignOptions) -> str:
    if opts.dask is not None:
        return f"dask:{opts.dask}"
    return "inprocess" if opts.workers <= 1 else "pool"


def _flyer(opts: CampaignOptions) -> Callable[[RunTask], list[dict[str, Any]]]:
    if opts.transport == "mavlink":
        from sitl.campaign.mavlink import fly_task_mavlink

        return fly_task_mavlink
    return run_task


def fly_batch(fly: Callable[[RunTask], list[dict[str, Any]]], tasks: list[RunTask]) -> list[list[dict[str, Any]]]:
    """One pool or Dask task: several runs in a row (a worker's kernels and files stay warm)."""
    return [fly(t) for t in tasks]


def batches(tasks: list[RunTask]) -> list[list[RunTask]]:
    """Runs per pool or Dask task: ``FAST_BATCH_RUNS`` on the fast engine, one on the scalar one
    (a scalar run is seconds long, and one run per task keeps the progress bar live)."""
    size = FAST_BATCH_RUNS if tasks and tasks[0].engine == "fast" else 1
    return [tasks[i:i + size] for i in range(0, len(tasks), size)]


def _execute(tasks: list[RunTask], fly: Callable[[RunTask], list[dict[str, Any]]],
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
                             initializer=_worker_init)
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
