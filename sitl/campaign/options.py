"""What a campaign run is asked for (``CampaignOptions``) and the error of one that cannot run as asked."""

from __future__ import annotations

from dataclasses import dataclass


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
