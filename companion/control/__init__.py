"""Pure control math: PID, NTSM and the proposed FTC (CONTROL_SPEC sections 2-3), with their
ESOs, adaptive laws, command filter, thrust/attitude extraction and rotor allocation."""
