"""Real third-party MAVLink peers against ``sitl run``. Marked ``peer``: run with
``pytest -m peer`` after ``pip install mavproxy``; skipped when MAVProxy is not installed."""

from __future__ import annotations

import json
import re
import selectors
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mavclient import free_udp_ports

from sitl.autopilot.params import ParamStore

pytestmark = pytest.mark.peer

MAVPROXY = shutil.which("mavproxy.py") or str(Path(sys.prefix, "bin", "mavproxy.py"))


def _mavproxy_until(args: list[str], done: re.Pattern[str], timeout: float,
                    type_after: tuple[str, str] | None = None) -> str:
    """Run MAVProxy until its output matches ``done`` (or the timeout), then stop it. With
    ``type_after = (marker, command)`` the command is typed on its console once the marker shows
    (``--cmd`` would run before the vehicle is known)."""
    mp = subprocess.Popen([sys.executable, MAVPROXY, *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True)
    out = ""
    typed = False
    try:
        assert mp.stdout is not None and mp.stdin is not None
        sel = selectors.DefaultSelector()
        sel.register(mp.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not done.search(out):
            if type_after is not None and not typed and type_after[0] in out:
                time.sleep(0.5)
                mp.stdin.write(type_after[1] + "\n")
                mp.stdin.flush()
                typed = True
            if sel.select(timeout=0.5):
                line = mp.stdout.readline()
                if not line:
                    break
                out += line
    finally:
        mp.kill()
        mp.wait(timeout=10)
    return out


@pytest.mark.skipif(not Path(MAVPROXY).exists(), reason="MAVProxy not installed (pip install mavproxy)")
def test_mavproxy_downloads_all_parameters_and_changes_mode(tmp_path: Path) -> None:
    ob, ob_remote, gcs, gcs_remote = free_udp_ports(4)
    sitl = subprocess.Popen(
        [sys.executable, "-m", "sitl.cli", "run", "--realtime", "--duration", "60", "--offboard-port", str(ob),
         "--offboard-remote-port", str(ob_remote), "--gcs-port", str(gcs), "--gcs-remote-port", str(gcs_remote),
         "--summary-json", str(tmp_path / "summary.json")],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    common = [f"--master=udpin:127.0.0.1:{gcs_remote}", "--non-interactive", f"--state-basedir={tmp_path}"]
    try:
        out = _mavproxy_until([*common, "--default-modules=param"], re.compile(r"Saved \d+ parameters"), 40)
        assert "Detected vehicle 1:1" in out, out[-2000:]
        got = re.search(r"Received (\d+) parameters", out)
        assert got is not None, out[-2000:]
        assert int(got.group(1)) == len(ParamStore())
        saved = (tmp_path / "mav.parm").read_text()
        assert re.search(r"^COM_OF_LOSS_T\s+1\.0+", saved, re.M)
        # MAVProxy 1.8.75's own "mode LAND" fails on PX4 vehicles (it hands pymavlink the PX4 mode
        # tuple where a string is expected: "required argument is not a float"), so we use its
        # generic COMMAND_LONG sender for the same DO_SET_MODE (base 1, main 4 AUTO, sub 6 LAND)
        interactive = [f"--master=udpin:127.0.0.1:{gcs_remote}", f"--state-basedir={tmp_path}",
                       "--default-modules=mode,cmdlong"]
        out = _mavproxy_until(interactive, re.compile(r"Mode LAND"), 30, ("Detected vehicle", "long DO_SET_MODE 1 4 6"))
        assert "DO_SET_MODE: ACCEPTED" in out
        assert "Mode LAND" in out, out[-2000:]
    finally:
        sitl.terminate()
        sitl.wait(timeout=10)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert any("AUTO_LAND" in e["text"] for e in summary["mode_changes"])


@pytest.mark.skipif(not Path(MAVPROXY).exists(), reason="MAVProxy not installed (pip install mavproxy)")
def test_mavproxy_against_the_ardupilot_personality_downloads_parameters_changes_mode_and_arms(tmp_path: Path) -> None:
    """MAVProxy takes the personality for an ArduCopter (its mode names, its
    parameters), downloads every parameter, switches to GUIDED_NOGPS by name and arms."""
    from companion.vehicle import FIRMWARE_PARAMS
    from sitl.autopilot.ardupilot_params import ardupilot_store

    ap = FIRMWARE_PARAMS / "ardupilot"
    ob, ob_remote, gcs, gcs_remote = free_udp_ports(4)
    sitl = subprocess.Popen(
        [sys.executable, "-m", "sitl.cli", "run", "--autopilot", "ardupilot", "--realtime", "--duration", "90",
         "--params", str(ap / "companion_guided.parm"), "--params", str(ap / "sitl_no_rc.parm"),
         "--offboard-port", str(ob), "--offboard-remote-port", str(ob_remote), "--gcs-port", str(gcs),
         "--gcs-remote-port", str(gcs_remote), "--summary-json", str(tmp_path / "summary.json")],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    common = [f"--master=udpin:127.0.0.1:{gcs_remote}", "--non-interactive", f"--state-basedir={tmp_path}"]
    try:
        out = _mavproxy_until([*common, "--default-modules=param"], re.compile(r"Saved \d+ parameters"), 40)
        got = re.search(r"Received (\d+) parameters", out)
        assert got is not None, out[-2000:]
        assert int(got.group(1)) == len(ardupilot_store())
        saved = (tmp_path / "mav.parm").read_text()
        assert re.search(r"^GUID_OPTIONS\s+8", saved, re.M) and re.search(r"^FS_THR_ENABLE\s+0", saved, re.M)
        interactive = [f"--master=udpin:127.0.0.1:{gcs_remote}", f"--state-basedir={tmp_path}",
                       "--default-modules=mode,arm"]
        out = _mavproxy_until(interactive, re.compile(r"GUIDED_NOGPS"), 30, ("Detected vehicle", "mode GUIDED_NOGPS"))
        assert "GUIDED_NOGPS" in out, out[-2000:]
        out = _mavproxy_until(interactive, re.compile(r"ARMED"), 30, ("GUIDED_NOGPS", "arm throttle"))
        assert "ARMED" in out, out[-2000:]
    finally:
        sitl.terminate()
        sitl.wait(timeout=10)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["autopilot"] == "ardupilot"
    assert any("GUIDED_NOGPS" in e["text"] for e in summary["mode_changes"])
    assert any(e["kind"] == "arm" for e in summary["arming"])
