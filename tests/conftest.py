"""Shared fixtures."""

from __future__ import annotations

import pytest

from companion.vehicle import VehicleModel, load_vehicle


@pytest.fixture(scope="session")
def vehicle() -> VehicleModel:
    return load_vehicle()
