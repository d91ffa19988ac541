"""``sitl linktable``: the link table, measured. The default mission (helix, no fault) flown by
``companion run --arm`` against ``sitl run --realtime`` through ``sitl relay`` on 127.0.0.1, once
clean and once per impairment and seed; each row against its target. A shell: it starts the three
processes, bounds every wait and always stops them.

Rows (the issue's targets): the first transmission of every command and parameter request lost
(RMSE <= 1.3x clean, exit 0); 10 % loss both ways (exit 0, no alarm, <= 1.3x); 30 % loss (exit 0,
lands, no alarm, <= 2x); delay uniform 0-5 ms with reordering (<= 1.3x, no alarm); 0-20 ms (exit 0,
no alarm, <= 3x); 10 % duplicates (<= 1.3x, no alarm); and the companion killed mid-helix and
started again under 10 % loss (it takes the airborne vehicle over and flies the mission from there:
exit 0, no alarm, <= 1.3x the same restart on a clean link). The ratio is the largest of the three
axes' ratios to the reference row's RMSE.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from companion.link.ports import free_udp_ports
from companion.vehicle import FIRMWARE_PARAMS
from sitl.processes import stop_all

FLIGHT_TIMEOUT_S = 90.0  # wall, the companion's own bound (a realtime helix mission takes ~20 s)


@dataclass(frozen=True)
class Row:
    name: str
    relay_args: tuple[str, ...]
    max_ratio: float | None  # RMSE bound against the clean flight (None: the clean flight itself)
    seeded: bool = False  # flown once per seed
    restart: bool = False  # the companion is killed mid-helix and started again (it takes over)
    baseline: str = "clean"  # the reference row for the RMSE ratio: "clean", or "restart" (a clean restart)


ROWS = (
    Row("clean", (), None),
    Row("first transmission of every command and parameter request lost", ("--drop-first-command",), 1.3),
    Row("10 % loss both ways", ("--loss", "0.1"), 1.3, seeded=True),
    Row("30 % loss both ways", ("--loss", "0.3"), 2.0, seeded=True),
    Row("delay uniform 0-5 ms (reordering)", ("--jitter-ms", "5"), 1.3),
    Row("delay uniform 0-20 ms (reordering)", ("--jitter-ms", "20"), 3.0),
    Row("10 % duplicates", ("--dup", "0.1"), 1.3),
    # a take-over flies its helix 1 s after taking the vehicle out of the failsafe's landing, so its
    # reference is the same restart on a clean link, not the clean flight from the ground
    Row("clean link, companion killed mid-helix (SIGKILL) and restarted", (), None, restart=True),
    Row("10 % loss, companion killed mid-helix (SIGKILL) and restarted", ("--loss", "0.1"), 1.3, restart=True,
        baseline="restart"),
)
KILL_AFTER_S = 13.0  # wall, from the companion's start: mid-helix (the helix runs ~9-17 s of autopilot time)
RESTART_AFTER_S = 1.0  # wall, from the kill: the autopilot's offboard-loss failsafe has acted by then


def _companion(comp_port: int, summary: Path) -> list[str]:
    return [sys.executable, "-m", "companion.cli", "run", "--connect", f"udpin:127.0.0.1:{comp_port}", "--arm",
            "--timeout", str(FLIGHT_TIMEOUT_S), "--summary-json", str(summary)]


def fly_through_relay(work: Path, tag: str, relay_args: tuple[str, ...], seed: int,
                      restart: bool = False) -> dict[str, Any]:
    """One flight; the companion's summary plus the relay's counts. With ``restart`` the first
    companion is killed mid-helix and the summary is the second one's (it takes the vehicle over)."""
    sitl_port, relay_port, gcs, gcs_remote, comp_port = free_udp_ports(5)
    py = sys.executable
    procs: list[subprocess.Popen[bytes]] = []
    summary = work / f"{tag}_companion.json"
    relay_out = work / f"{tag}_relay.json"
    try:
        procs.append(subprocess.Popen(
            [py, "-m", "sitl.cli", "run", "--realtime", "--duration", str(FLIGHT_TIMEOUT_S + 20.0),
             "--params", str(FIRMWARE_PARAMS / "px4" / "companion_offboard.params"),
             "--offboard-port", str(sitl_port), "--offboard-remote-port", str(relay_port),
             "--gcs-port", str(gcs), "--gcs-remote-port", str(gcs_remote)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        procs.append(subprocess.Popen(
            [py, "-m", "sitl.cli", "relay", "--listen", str(relay_port), "--forward", f"127.0.0.1:{comp_port}",
             "--seed", str(seed), "--duration", str(FLIGHT_TIMEOUT_S + 10.0), *relay_args],
            stdout=relay_out.open("w"), stderr=subprocess.DEVNULL))
        if restart:
            first = subprocess.Popen(_companion(comp_port, work / f"{tag}_first.json"),
                                     stdout=subprocess.DEVNULL, stderr=(work / f"{tag}_first.log").open("w"))
            procs.append(first)
            time.sleep(KILL_AFTER_S)
            first.kill()  # no goodbye: what a crash or a power cut of the companion looks like
            first.wait(timeout=10)
            time.sleep(RESTART_AFTER_S)
        comp = subprocess.run(_companion(comp_port, summary),
                              stdout=subprocess.DEVNULL, stderr=(work / f"{tag}_companion.log").open("w"),
                              timeout=FLIGHT_TIMEOUT_S + 30.0)
    finally:
        stop_all(procs)
    out: dict[str, Any] = json.loads(summary.read_text()) if summary.exists() else {"phase": "no summary"}
    out["exit_code"] = comp.returncode
    text = relay_out.read_text().strip()
    out["relay"] = json.loads(text.splitlines()[-1]) if text else {}
    if restart:
        ev = [e["event"] for e in out.get("events", [])]
        out["took_over"] = any(e.startswith("airborne at take-over") for e in ev)
    return out


def row_verdict(row: Row, res: dict[str, Any], clean: list[float] | None) -> tuple[float | None, bool]:
    rmse = res.get("rmse_m") or [None, None, None]
    ratio = None
    if clean is not None and all(v is not None for v in rmse):
        ratio = max(r / c for r, c in zip(rmse, clean, strict=True))
    ok = res["exit_code"] == 0 and res.get("phase") == "done" and not res.get("alarms")
    if row.restart:
        ok = ok and bool(res.get("took_over"))  # flown from where the vehicle was, not a new take-off
    if row.max_ratio is not None:
        ok = ok and ratio is not None and ratio <= row.max_ratio
    return ratio, ok


def run_linktable(seeds: int = 4, out: Path | None = None, only: str | None = None) -> int:
    """Fly every row (seeded rows ``seeds`` times; ``only``: the clean row and the rows whose name
    contains it), print the table; 0 when every row meets its target."""
    work = out or Path(tempfile.mkdtemp(prefix="am_linktable_"))
    work.mkdir(parents=True, exist_ok=True)
    print(f"sitl linktable: companion run --arm | sitl relay | sitl run --realtime, default helix mission, "
          f"no fault; files in {work}")
    print(f"{'impairment':64s} {'seed':>4s} {'exit':>4s} {'RMSE x/y/z [mm]':>19s} {'ratio':>6s} {'target':>6s} "
          f"{'alarm':>5s} {'resends':>7s} {'wall':>6s}  result")
    references: dict[str, list[float]] = {}
    records = []
    all_ok = True
    for row in ROWS:
        if only is not None and row.max_ratio is not None and only not in row.name:
            continue
        if only is not None and row.restart and row.max_ratio is None and only not in row.name:
            continue
        for seed in (range(1, seeds + 1) if row.seeded else (0,)):
            t0 = time.monotonic()
            tag = f"{row.relay_args[0].strip('-') if row.relay_args else 'clean'}{'_restart' * row.restart}_{seed}"
            res = fly_through_relay(work, tag, row.relay_args, seed, row.restart)
            wall = time.monotonic() - t0
            if row.max_ratio is None and res.get("rmse_m") and None not in res["rmse_m"]:
                references["restart" if row.restart else "clean"] = list(res["rmse_m"])
            ratio, ok = row_verdict(row, res, references.get(row.baseline))
            all_ok = all_ok and ok
            rmse = res.get("rmse_m") or [None] * 3
            mm = "/".join("-" if v is None else f"{v * 1000:.1f}" for v in rmse)
            resends = res.get("commands", {}).get("resends", 0) + res.get("params", {}).get("resends", 0)
            print(f"{row.name:64s} {seed if row.seeded else '':>4} {res['exit_code']:>4d} {mm:>19s} "
                  f"{'-' if ratio is None else f'{ratio:.2f}':>6s} "
                  f"{'-' if row.max_ratio is None else f'{row.max_ratio:g}x':>6s} "
                  f"{len(res.get('alarms') or []):>5d} {resends:>7d} {wall:5.1f}s  {'ok' if ok else 'MISSED'}",
                  flush=True)
            records.append({"row": row.name, "seed": seed, "ratio": ratio, "ok": ok, "wall_s": round(wall, 1),
                            **{k: res.get(k) for k in ("exit_code", "phase", "rmse_m", "alarms", "commands",
                                                       "params", "samples", "watchdog_stops", "odometry_delay",
                                                       "relay")}})
    (work / "linktable.json").write_text(json.dumps(records, indent=2))
    print(f"{sum(1 for r in records if r['ok'])}/{len(records)} flights met their targets")
    return 0 if all_ok else 1
