"""What a campaign run is asked for (``CampaignOptions``) and the error of one that cannot run as asked."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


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
    autopilot: str | None = None  # "px4" or "ardupilot" (None: the spec's)
    autopilot_version: str | None = None  # None: the spec's (or, with autopilot given, its newest)
    sensing: str | None = None  # a sensing profile's name or file (None: the spec's)


def autopilot_for(spec: Any, opts: CampaignOptions) -> tuple[str, str]:
    """(autopilot, release) the rates path flies: the options' over the spec's (an autopilot asked for
    without a release takes its newest)."""
    from sitl.autopilot.params import PX4_VERSIONS
    from sitl.bridge.personality import ARDUPILOT_VERSIONS

    autopilot = opts.autopilot or spec.autopilot
    if autopilot not in ("px4", "ardupilot"):
        raise CampaignError(f"autopilot must be px4 or ardupilot, got {autopilot!r}")
    versions = PX4_VERSIONS if autopilot == "px4" else ARDUPILOT_VERSIONS
    if opts.autopilot_version is not None:
        version = opts.autopilot_version
    elif opts.autopilot is None or opts.autopilot == spec.autopilot:
        version = spec.autopilot_version
    else:
        version = "1.16" if autopilot == "px4" else "4.6"
    if version not in versions:
        raise CampaignError(f"{autopilot} version must be one of {', '.join(versions)}, got {version!r}")
    return autopilot, version
