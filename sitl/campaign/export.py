"""Campaign records as a table for pandas or polars: one row per (run, controller), the sampled
conditions as columns (``sitl campaign report DIR --csv FILE --parquet FILE``).

Columns: ``run``, ``controller``, ``path``, every sampled condition as ``cond.<key>`` (a condition a
run did not sample is empty), every scalar of the record as it is, vectors split per axis
(``rmse_m_x``, ``rmse_m_y``, ``rmse_m_z``; per rotor ``rho_hat_final_1`` .. ``_4``), and the alarms as
``alarm_count``, ``first_alarm_rotor`` and ``first_alarm_t_s``. Parquet needs pyarrow (the
``parquet`` extra); the CSV writer is the standard library's.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any

AXES = ("x", "y", "z")
LEADING = ("run", "controller", "path")


def _split(key: str, value: list[Any]) -> dict[str, Any]:
    names = AXES if len(value) == 3 else tuple(str(i + 1) for i in range(len(value)))
    return {f"{key}_{n}": v for n, v in zip(names, value, strict=True)}


def flatten(record: dict[str, Any]) -> dict[str, Any]:
    """One record as one flat row (see the module docstring)."""
    row: dict[str, Any] = {k: record.get(k) for k in LEADING}
    for k, v in sorted(record.get("conditions", {}).items()):
        row[f"cond.{k}"] = v
    for k, v in sorted(record.items()):
        if k in LEADING or k in ("conditions", "alarms"):
            continue
        if isinstance(v, list):
            row.update(_split(k, v))
        elif not isinstance(v, dict):
            row[k] = v
    alarms = record.get("alarms") or []
    row["alarm_count"] = len(alarms)
    row["first_alarm_rotor"] = alarms[0]["rotor"] if alarms else None
    row["first_alarm_t_s"] = alarms[0]["t_s"] if alarms else None
    return row


def rows(records: Sequence[dict[str, Any]]) -> tuple[list[str], list[dict[str, Any]]]:
    """The flat rows and their columns (the union, leading columns first, the rest in first-seen order)."""
    flat = [flatten(r) for r in records]
    columns: dict[str, None] = dict.fromkeys(LEADING)
    for r in flat:
        columns.update(dict.fromkeys(r))
    return list(columns), flat


def write_csv(records: Sequence[dict[str, Any]], path: Path) -> Path:
    columns, flat = rows(records)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns, restval="")
        w.writeheader()
        w.writerows(flat)
    return path


def write_parquet(records: Sequence[dict[str, Any]], path: Path) -> Path:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise RuntimeError("--parquet needs pyarrow: pip install 'aerial-manipulator-ftc[parquet]' "
                           "(or pip install pyarrow)") from None
    columns, flat = rows(records)
    table = pa.table({c: [r.get(c) for r in flat] for c in columns})
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)
    return path
