"""Child processes of the harnesses (a shell): stopped for sure, politely first."""

from __future__ import annotations

import subprocess
from collections.abc import Iterable
from typing import Any


def stop_all(procs: Iterable[subprocess.Popen[Any] | None], timeout_s: float = 10.0) -> None:
    """SIGTERM each process still running, wait up to ``timeout_s`` for it, then SIGKILL."""
    for p in procs:
        if p is None:
            continue
        if p.poll() is None:
            p.terminate()
        try:
            p.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=timeout_s)
