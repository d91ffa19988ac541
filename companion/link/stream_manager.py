"""The telemetry streams a run needs: their SET_MESSAGE_INTERVAL requests and
answers, the samples taken in time order (streams.py), the rates measured once the requests have
settled, and staleness (the watchdog's input). Wall time comes in as an argument.

The three streams the loop reads come at the control rate (ESC_STATUS too on a vehicle with
``[rotors] max_rpm``); the PX4 onboard defaults it does not read are switched off: at 250 Hz a
921600-baud serial link has no room left for them, and in lockstep they are frame time (PX4 answers
every request in order).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from companion.link.commands import CommandWork
from companion.link.dialect import ESC_STATUS_ID
from companion.link.streams import SampleStream

ODOMETRY_ID = 331
HIGHRES_IMU_ID = 105
ACTUATOR_OUTPUT_STATUS_ID = 375
ATTITUDE_ID, ATTITUDE_QUATERNION_ID, LOCAL_POSITION_NED_ID, SERVO_OUTPUT_RAW_ID = 30, 31, 32, 36
RAW_IMU_ID = 27  # ArduPilot's IMU stream before 4.6 (HIGHRES_IMU only from 4.6, on boards over 1 MB flash)
ESC_TELEMETRY_1_TO_4_ID = 11030  # ArduPilot's ESC telemetry (ardupilotmega.xml): rpm of ESCs 1-4, no time stamp
# the measured rotor speeds, on a vehicle whose file gives max_rpm: PX4's ESC_STATUS, ArduPilot's own message
ESC_STREAMS = {"px4": (("ESC_STATUS", ESC_STATUS_ID),),
               "ardupilot": (("ESC_TELEMETRY_1_TO_4", ESC_TELEMETRY_1_TO_4_ID),)}
# the pose: PX4 sends ODOMETRY; ArduPilot cannot (not in its streamable messages, GCS_Common.cpp), its
# pose is LOCAL_POSITION_NED + ATTITUDE_QUATERNION (companion/link/pose.py)
POSE_STREAMS = {"px4": (("ODOMETRY", ODOMETRY_ID),),
                "ardupilot": (("LOCAL_POSITION_NED", LOCAL_POSITION_NED_ID),
                              ("ATTITUDE_QUATERNION", ATTITUDE_QUATERNION_ID))}
# the estimator's inputs: ArduPilot has no ACTUATOR_OUTPUT_STATUS, SERVO_OUTPUT_RAW instead (servo_outputs.py)
ESTIMATOR_STREAMS = {"px4": (("HIGHRES_IMU", HIGHRES_IMU_ID), ("ACTUATOR_OUTPUT_STATUS", ACTUATOR_OUTPUT_STATUS_ID)),
                     "ardupilot": (("HIGHRES_IMU", HIGHRES_IMU_ID), ("SERVO_OUTPUT_RAW", SERVO_OUTPUT_RAW_ID))}
# ArduPilot's attitude target: the rates sent cancel its hold of their integral (control/autopilot_target.py)
ATTITUDE_TARGET_ID = 83
TARGET_STREAMS = {"px4": (), "ardupilot": (("ATTITUDE_TARGET", ATTITUDE_TARGET_ID),)}
# onboard default streams the loop does not read, switched off
UNUSED_STREAMS = {"px4": (("ATTITUDE", ATTITUDE_ID), ("ATTITUDE_QUATERNION", ATTITUDE_QUATERNION_ID),
                          ("LOCAL_POSITION_NED", LOCAL_POSITION_NED_ID)),
                  "ardupilot": (("ATTITUDE", ATTITUDE_ID),)}
COUNTED = ("ODOMETRY", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "HIGHRES_IMU", "ACTUATOR_OUTPUT_STATUS",
           "SERVO_OUTPUT_RAW", "RAW_IMU", "ESC_TELEMETRY_1_TO_4")


class StreamManager:
    """Requests, answers, rates and staleness of the run's telemetry streams."""

    def __init__(self, control_hz: float, with_esc_status: bool, prestream_s: float,
                 log: Callable[[str], None]) -> None:
        self.control_hz, self.with_esc_status, self.prestream_s = control_hz, with_esc_status, prestream_s
        self.log = log
        self.counts = {n: 0 for n in COUNTED}
        self.samples = {n: SampleStream(n) for n in (*COUNTED, "ESC_STATUS")}
        self.rates_hz: dict[str, float] = {}
        self.requested = False
        self.pose_streams: tuple[str, ...] = ("ODOMETRY",)  # the profile's (set by request)
        self.estimator_streams: tuple[str, ...] = ("HIGHRES_IMU", "ACTUATOR_OUTPUT_STATUS")
        self.autopilot_version: tuple[int, int, int] | None = None  # from AUTOPILOT_VERSION, when it came
        self._link: Any = None
        self._profile = "px4"
        self.refused: str | None = None  # the autopilot refused a pose stream: the run cannot fly
        self.watchdog_armed = False  # once the autopilot confirmed (or never answered) the ODOMETRY rate
        self.last_fresh_wall: float | None = None  # wall time of the last new pose sample
        self._pending = 0
        # (autopilot time, counts) from the first sample after every request was answered: the rates
        # are measured from there (a lost request is resent first); -1: the next sample sets it
        self._settled: tuple[float, dict[str, int]] | None = None

    # ---- requests ------------------------------------------------------------------------------

    def request(self, link: Any, profile: str) -> None:
        """Every stream's interval for the profile ("px4" or "ardupilot"), once; each answer is its
        own (commands.py)."""
        hz = self.control_hz
        self.requested = True
        self._link, self._profile = link, profile
        self.pose_streams = tuple(n for n, _ in POSE_STREAMS[profile])
        self.estimator_streams = tuple(n for n, _ in ESTIMATOR_STREAMS[profile])
        esc = ESC_STREAMS[profile] if self.with_esc_status else ()
        own = (*POSE_STREAMS[profile], *ESTIMATOR_STREAMS[profile], *TARGET_STREAMS[profile], *esc)
        for name, mid, rate in (*((n, i, hz) for n, i in own),
                                *((n, i, 0.0) for n, i in UNUSED_STREAMS[profile])):
            link.request_interval(mid, rate, on_done=self._answer(name, rate))
            self._pending += 1

    def _answer(self, name: str, hz: float) -> Callable[[CommandWork], None]:
        """What the SET_MESSAGE_INTERVAL of one stream's answer (or its last timeout) means."""
        def done(work: CommandWork) -> None:
            self._pending -= 1
            if self._pending == 0:
                self._settled = (-1.0, {})
            what = f"at {hz:g} Hz" if hz > 0 else "off"
            pose = name in self.pose_streams
            if work.result is None:
                self.log(f"no answer to SET_MESSAGE_INTERVAL for {name} {what} after {work.attempts} "
                         "transmissions: the stream check decides")
                if pose:
                    self.watchdog_armed = True  # the watchdog guards the stream that does come
                return
            if work.result != 0:
                if pose:
                    self.log(f"autopilot refused {name} at {hz:g} Hz (result {work.result})")
                    self.refused = f"{name} refused (result {work.result})"
                    return
                if name == "HIGHRES_IMU" and self._profile == "ardupilot" and hz > 0:
                    self._fall_back_to_raw_imu(hz, work.result)
                    return
                self.log(f"autopilot refused {name} {what} (result {work.result}): carrying on")
            elif pose:
                self.watchdog_armed = True
        return done

    def _fall_back_to_raw_imu(self, hz: float, result: int) -> None:
        """ArduPilot before 4.6 (or on a 1 MB board) has no HIGHRES_IMU: RAW_IMU instead (same rate)."""
        v = self.autopilot_version
        if v is None:
            why = "ArduPilot before 4.6 or a 1 MB board"
        elif v < (4, 6, 0):
            why = f"ArduPilot {v[0]}.{v[1]}.{v[2]} has none (HIGHRES_IMU came with 4.6)"
        else:
            why = f"ArduPilot {v[0]}.{v[1]}.{v[2]} on a board without it (1 MB flash)"
        self.log(f"autopilot refused HIGHRES_IMU (result {result}): {why}; the estimator reads RAW_IMU instead")
        self.estimator_streams = tuple("RAW_IMU" if n == "HIGHRES_IMU" else n for n in self.estimator_streams)
        self._settled = None  # the rates are measured again once this request is answered too
        self._pending += 1
        self._link.request_interval(RAW_IMU_ID, hz, on_done=self._answer("RAW_IMU", hz))

    # ---- samples -------------------------------------------------------------------------------

    def count(self, typ: str) -> None:
        if typ in self.counts:
            self.counts[typ] += 1

    def take(self, name: str, time_usec: int) -> bool:
        """Whether a sample is newer than the last of its stream (streams.py). A clock that went back
        by more than a second is an autopilot that restarted: the stream starts again."""
        s = self.samples[name]
        if s.last_us is not None and s.last_us - time_usec > 1_000_000:
            self.log(f"{name}: the autopilot's clock went back {(s.last_us - time_usec) / 1e6:.1f} s "
                     "(a restart): taking its samples from here")
            s.reset()
        return s.accept(time_usec)

    def fresh(self, now_wall_s: float) -> None:
        """A new pose sample arrived at this wall time."""
        self.last_fresh_wall = now_wall_s

    def stale(self, now_wall_s: float, stale_s: float) -> bool:
        """The watchdog: the pose, once it flowed, older than stale_s (wall)."""
        return (self.watchdog_armed and self.last_fresh_wall is not None
                and now_wall_s - self.last_fresh_wall > stale_s)

    # ---- the rate check ------------------------------------------------------------------------

    def on_sample_time(self, t: float) -> None:
        """Autopilot time of each pose sample: the rate window opens at the first one after the last
        request was answered."""
        if self._settled is not None and self._settled[0] < 0.0:
            self._settled = (t, dict(self.counts))

    def window_ready(self, t: float) -> bool:
        """Half the prestream of samples since the requests settled (right away on a clean link)."""
        return self._settled is not None and self._settled[0] >= 0.0 and t - self._settled[0] >= 0.5 * self.prestream_s

    def check(self, t: float) -> bool:
        """Do the requested streams arrive? Rates over the window (autopilot time). The control loop
        needs its pose streams at half the requested rate at least (a slow serial link cannot carry
        250 Hz: say so and stop); the rotor-fault estimator runs on whatever comes."""
        assert self._settled is not None
        t0, counts_from = self._settled
        window_s = max(t - t0, 1e-6)
        want = self.control_hz
        for name, n in self.counts.items():
            self.rates_hz[name] = round((n - counts_from.get(name, 0)) / window_s, 1)
        for name in self.estimator_streams:
            r = self.rates_hz[name]
            if r < 0.5 * want:
                self.log(f"{name} arrives at {r:g} Hz of the {want:g} Hz requested: the rotor-fault "
                         "estimator " + ("is off" if r == 0 else "runs slower"))
        ok = True
        for name in self.pose_streams:
            r = self.rates_hz[name]
            if r < 0.5 * want:
                self.log(f"{name} arrives at {r:g} Hz of the {want:g} Hz requested: stopping "
                         "(lower --rate, or give the link more bandwidth)")
                ok = False
        return ok

    def summary(self) -> dict[str, dict[str, int]]:
        return {n: {"taken": v.taken, "stale": v.stale, "duplicate": v.duplicate}
                for n, v in self.samples.items() if v.taken or v.stale or v.duplicate}
