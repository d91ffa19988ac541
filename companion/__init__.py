"""Companion-computer side: the fault-tolerant controller, its estimators and the MAVLink service.

Never imports :mod:`sitl` (docs/design/architecture.md section 2).
"""

__version__ = "0.1.0"
