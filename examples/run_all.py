"""Run every example in this folder (what `make examples` and `make test` do): each must exit 0.

    .venv/bin/python examples/run_all.py [--quick]
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
EXAMPLES = ("fly_helix.py", "inject_rotor_fault.py", "campaign_and_plot.py", "own_vehicle.py")


def main() -> int:
    quick = ["--quick"] if "--quick" in sys.argv[1:] else []
    failed = []
    with tempfile.TemporaryDirectory(prefix="examples_") as tmp:
        for name in EXAMPLES:
            extra = ["--out", str(Path(tmp) / "campaign")] if name == "campaign_and_plot.py" else []
            t0 = time.monotonic()
            done = subprocess.run([sys.executable, str(HERE / name), *quick, *extra], capture_output=True,
                                  text=True, timeout=600)
            status = "ok" if done.returncode == 0 else f"FAILED (exit {done.returncode})"
            print(f"examples/{name}: {status} in {time.monotonic() - t0:.1f} s")
            if done.returncode != 0:
                failed.append(name)
                print(done.stdout[-3000:], done.stderr[-3000:], sep="\n", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
