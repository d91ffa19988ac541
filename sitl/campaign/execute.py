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
import json
import os
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sitl.campaign.executors import Progress, execute, executor_name, raise_interrupt
from sitl.campaign.options import CampaignError, CampaignOptions, autopilot_for
from sitl.campaign.records import SPEED_KEYS, identity, open_dir, read_records, write_summary
from sitl.campaign.run import RunTask, cached_gains, run_task
from sitl.campaign.spec import CampaignSpec

# the names other modules import from here
__all__ = ["FAST_PATHS", "SPEED_KEYS", "CampaignError", "CampaignOptions", "check_options", "engine_for",
           "read_records", "run_campaign", "selected_controllers", "tasks_to_fly", "write_summary"]


FAST_PATHS = ("torque", "rates")  # what sitl.fast flies
# runs.jsonl reaches the disk at least this often [s]: an interrupt or a crash loses at most
# the runs of the last second, which resuming flies again
FSYNC_EVERY_S = 1.0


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
    autopilot, _ = autopilot_for(spec, opts)
    if autopilot == "ardupilot" and (opts.path != "rates" or opts.transport != "inprocess"):
        raise CampaignError("the ArduCopter core flies the rates path in process (--path rates, --transport "
                            "inprocess): ArduPilot has no torque input, and the MAVLink transport starts PX4")
    if (opts.sensing or spec.sensing) != "ideal" and (opts.path != "rates" or opts.transport != "inprocess"):
        raise CampaignError("a sensing profile flies the rates path in process only so far (--path rates, --transport "
                            "inprocess): the torque path, the MAVLink transport and the fast engine still read the "
                            "true state")
    engine_for(spec, opts)
    selected_controllers(spec, opts)


def engine_for(spec: CampaignSpec, opts: CampaignOptions) -> str:
    """The engine the runs fly: "scalar" or "fast"; a CampaignError for a fast engine asked where it
    cannot fly (with what to install when numba is missing). "auto" is fast wherever it can be."""
    from companion import jit

    reason = None
    if spec.fault_model != "rotor":
        reason = "the paper's fault model (Eq. 8 on U1..U4) flies on the scalar engine only"
    elif autopilot_for(spec, opts)[0] != "px4":
        reason = "the ArduCopter core flies on the scalar engine only"
    elif (opts.sensing or spec.sensing) != "ideal":
        reason = "a sensing profile flies on the scalar engine only so far"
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
                             opts.seed, opts.estimator or spec.estimator, engine, spec.survival_error_m,
                             *autopilot_for(spec, opts), opts.sensing or spec.sensing))
    return tasks


def _flyer(opts: CampaignOptions) -> Callable[[RunTask], list[dict[str, Any]]]:
    if opts.transport == "mavlink":
        from sitl.campaign.mavlink import fly_task_mavlink

        return fly_task_mavlink
    return run_task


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
    signal.signal(signal.SIGINT, raise_interrupt)
    signal.signal(signal.SIGTERM, raise_interrupt)
    fd = os.open(jsonl, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    progress = Progress(len(tasks), opts.quiet)
    synced = time.monotonic()
    try:
        for recs in execute(tasks, fly, opts):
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
             "executor": executor_name(opts), "engine": engine_for(spec, opts)}
    summary = summarize(read_records(jsonl), identity(spec, opts), speed)
    write_summary(out, summary)
    return summary


