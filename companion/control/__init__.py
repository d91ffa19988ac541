"""Pure control math: PID, NTSM and the proposed FTC (docs/design/control.md sections 2-3), with their
ESOs, adaptive laws, command filter, thrust/attitude extraction and rotor allocation."""
