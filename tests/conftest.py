"""Shared fixtures."""

from __future__ import annotations

import pytest

from companion.vehicle import VehicleModel, load_vehicle


@pytest.fixture(scope="session")
def vehicle() -> VehicleModel:
    return load_vehicle()


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels_warm() -> None:
    """Compile (or load from numba's cache) the compiled plant's kernels once, before any test: a SITL
    subprocess started by a test then loads them from the cache (~0.4 s) instead of compiling them
    (~4 s on a fresh machine) inside one of the test's bounded waits."""
    from companion import jit

    if jit.available():
        from sitl.autopilot.compiled import kernel
        from sitl.plant.compiled import kernels

        kernels()
        kernel()
