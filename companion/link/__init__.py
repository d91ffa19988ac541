"""MAVLink side of the companion: connection, autopilot profiles, frames, telemetry, setpoints."""
