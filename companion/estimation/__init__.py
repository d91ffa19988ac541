"""Actuator-fault estimation from telemetry alone (pure math, no I/O)."""
