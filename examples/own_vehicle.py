"""Fly your own vehicle: write a vehicle file (here the shipped one with a heavier, longer arm and
stronger rotors), see the gains the controller derives for it, and fly it in process through a rotor
fault on the rates path (the companion's cascade over the PX4-like core, no sockets).

    .venv/bin/python examples/own_vehicle.py [--vehicle my_vehicle.toml]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from companion.cli import main as companion_main
from companion.vehicle import DEFAULT_VEHICLE, FIRMWARE_PARAMS, load_vehicle
from sitl.campaign.run import RunTask, run_task


def heavier_arm_vehicle(directory: Path) -> Path:
    """The shipped vehicle file with 0.25 kg, 0.30 m links and 14 N rotors."""
    text = DEFAULT_VEHICLE.read_text()
    text = (text.replace('name = "aerial_manipulator"', 'name = "heavy_arm"')
                .replace("max_thrust_n = 10.0", "max_thrust_n = 14.0")
                .replace("mass_kg = 0.10", "mass_kg = 0.25")
                .replace("length_m = 0.20", "length_m = 0.30")
                .replace("com_m = 0.10", "com_m = 0.15")
                .replace("inertia_kg_m2 = 3.3333333e-4", "inertia_kg_m2 = 1.875e-3"))
    path = directory / "heavy_arm.toml"
    path.write_text(text)
    return path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicle", type=Path, default=None, help="your vehicle file (default: a heavier-arm copy)")
    ap.add_argument("--quick", action="store_true", help="a 5 s flight instead of 8 s")
    args = ap.parse_args()
    vehicle = args.vehicle or heavier_arm_vehicle(Path(tempfile.mkdtemp(prefix="own_vehicle_")))
    v = load_vehicle(vehicle)  # validated: an error names the file, the key and the rule
    print(f"{v.name}: {v.total_mass_kg:.2f} kg with the arm, {v.rotors.max_thrust_n:g} N rotors")
    gains = FIRMWARE_PARAMS / "controllers" / "rates" / "ftc_tuned.toml"
    companion_main(["gains", "show", "--gains", str(gains), "--vehicle", str(vehicle)])
    conditions = {"fault.kind": "loe", "fault.rotor": 1, "fault.effectiveness": 0.7, "fault.onset_s": 1.0}
    task = RunTask(0, conditions, str(FIRMWARE_PARAMS / "scenarios" / "nofault.toml"), str(vehicle),
                   (str(gains),), "rotor", "rates", 5.0 if args.quick else 8.0, 1.0, "sampled", 1)
    (rec,) = run_task(task)
    rmse = "/".join(f"{x * 1000:.1f}" for x in rec["rmse_m"])
    alarm = rec["alarms"][0] if rec["alarms"] else None
    print(f"30 % loss on rotor 1 at 1 s: {'survived' if rec['survived'] else 'lost'}, RMSE x/y/z {rmse} mm, "
          f"alarm {'rotor ' + str(alarm['rotor']) + ' at ' + format(alarm['t_s'], '.2f') + ' s' if alarm else 'none'}")
    return 0 if rec["survived"] else 1


if __name__ == "__main__":
    sys.exit(main())
