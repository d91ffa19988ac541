"""Sensor models in the plant's world: the IMU and the aiding sensors a companion's autopilot fuses,
as pure laws and small stateful models seeded per run and per sensor (docs/design/sensing.md)."""
