"""Autopilot parameter files, read (pure: a path in, entries out, no link).

QGroundControl ``.params`` (TAB separated: vehicle, component, name, value, MAV_PARAM_TYPE) and
ArduPilot / MAVProxy ``.parm`` (``NAME VALUE`` or ``NAME,VALUE``), ``#`` comments in both
(docs/design/mavlink.md section 5). ``companion params`` pushes them to a live autopilot
(``companion/params.py``); the control maths reads the rate-loop gains from them
(``companion/control/derive.py``) without touching a socket.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class ParamEntry:
    name: str
    value: float
    ptype: int | None  # None: not given by the file (.parm)


class ParamFileError(ValueError):
    pass


def read_param_file(path: str | Path) -> list[ParamEntry]:
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ParamFileError(f"{p}: cannot read ({exc.strerror})") from None
    out = []
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if "\t" in line and len(line.split("\t")) == 5:
            _, _, name, value, ptype = line.split("\t")
            try:
                out.append(ParamEntry(name, float(value), int(ptype)))
            except ValueError:
                raise ParamFileError(f"{p}:{lineno}: {name}: value and type must be numbers") from None
            continue
        cols = line.replace(",", " ").split()
        if len(cols) != 2:
            raise ParamFileError(f"{p}:{lineno}: expected 'NAME VALUE' (.parm) or 5 TAB-separated columns (.params)")
        try:
            number = float(int(cols[1], 16)) if cols[1].lower().startswith("0x") else float(cols[1])
        except ValueError:
            raise ParamFileError(f"{p}:{lineno}: {cols[0]}: value must be a number") from None
        out.append(ParamEntry(cols[0], number, None))
    return out
