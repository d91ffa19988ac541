"""The SITL's MAVLink endpoint, in parts (docs/design/architecture.md 2): ``shell`` (sockets, clocks, the frame
loop: ``Bridge``), ``telemetry``, ``command_server``, ``param_server``, ``faults``,
``offboard_input`` and ``lockstep``."""

from sitl.bridge.shell import Bridge, BridgeConfig, decode_mode

__all__ = ["Bridge", "BridgeConfig", "decode_mode"]
