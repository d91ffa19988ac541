"""SITL side: the simulated aerial manipulator, a PX4-like autopilot core, the MAVLink bridge
and the in-process experiments. May import :mod:`companion` (docs/design/architecture.md section 2)."""
