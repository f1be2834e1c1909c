"""kill -9 of the companion against real PX4 SIH (issue 17: "a killed companion: the vehicle lands or holds level
on PX4 and on ArduPilot"; the ArduCopter test is in test_arducopter_flight.py).

flightctl flies the paper's profile with rate setpoints; once PX4 reports the vehicle in the air in OFFBOARD, the
companion's process group is killed with SIGKILL (no land command, no goodbye). PX4 holds the last setpoint for
COM_OF_LOSS_T (flightctl sets it to 0.3 s and reads it back; its rate setpoints are limited to 30 deg per
COM_OF_LOSS_T), then runs its offboard-loss failsafe (COM_OBL_RC_ACT; without RC it returns). What happened is
read by an independent pymavlink client on PX4's ground-station link (UDP 18570 + instance), not from flightctl:
PX4's heartbeat (armed, mode), ATTITUDE (tilt), LOCAL_POSITION_NED (its estimated height), EXTENDED_SYS_STATE
(landed) and SIH's true altitude (HIL_STATE_QUATERNION; EKF2's height drifts by 0.2-0.7 m in a flight).
The vehicle must not tip over, must leave OFFBOARD, and must end landed and disarmed or armed, level and in the
air in a mode of PX4's own. Every wait is bounded and on PX4's clock where it watches the vehicle (its ATTITUDE
time stamps), so a loaded machine slows the test but does not fail it; the companion and PX4 are always
stopped.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from tests.firmware import harness
from tests.firmware.test_px4_sih import SETTLE_S, VEHICLE

OFFBOARD_MAIN_MODE = 6
#: the vehicle is in the air above this height over the pad [m] (PX4's LOCAL_POSITION_NED)
AIRBORNE_M = 0.5
#: seconds of PX4's clock between "in the air in OFFBOARD" and the kill (mid-mission); after it, watched until
#: PX4 has landed and disarmed, for at most WATCH_S (its return from a metre up lands in 10-20 s)
KILL_AFTER_S, WATCH_S = 2.0, 40.0


class GcsWatcher:
    """PX4's state as a ground station sees it (a thread on the GCS link of PX4 instance ``instance``)."""

    def __init__(self, instance: int) -> None:
        self.instance = instance
        self.lock = threading.Lock()
        self.boot_s = None           # PX4's clock: the newest ATTITUDE time stamp [s]
        self.armed = None
        self.main_mode = self.sub_mode = None
        self.landed_state = None
        self.z0 = None               # LOCAL_POSITION_NED z on the pad [m, down]
        self.height_m = None         # PX4's estimate above the pad [m]
        self.alt0_mm = None          # SIH's true altitude on the pad [mm AMSL]
        self.true_height_m = None    # ... and above it now [m]
        #: (boot s, tilt deg, true height m, armed, main mode, sub mode, landed state, PX4's height m)
        self.samples: list = []
        self.texts: list = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(5.0)

    def _run(self) -> None:
        intervals_us = {30: 20_000, 32: 20_000, 245: 100_000, 115: 20_000}
        types = ["HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "EXTENDED_SYS_STATE", "STATUSTEXT",
                 "HIL_STATE_QUATERNION"]
        for m in harness.px4_gcs_messages(self.instance, intervals_us, types, self._stop.is_set):
            if m.get_srcSystem() == 1 + self.instance:
                self._take(m)

    def _take(self, m) -> None:
        k = m.get_type()
        with self.lock:
            if k == "HEARTBEAT" and m.get_srcComponent() == 1:
                self.armed = bool(m.base_mode & 128)
                self.main_mode, self.sub_mode = (m.custom_mode >> 16) & 0xFF, (m.custom_mode >> 24) & 0xFF
            elif k == "LOCAL_POSITION_NED":
                if self.z0 is None:
                    self.z0 = m.z
                self.height_m = self.z0 - m.z
            elif k == "HIL_STATE_QUATERNION":
                if self.alt0_mm is None:
                    self.alt0_mm = m.alt
                self.true_height_m = (m.alt - self.alt0_mm) * 1e-3
            elif k == "EXTENDED_SYS_STATE":
                self.landed_state = m.landed_state
            elif k == "STATUSTEXT":
                self.texts.append(m.text)
            elif k == "ATTITUDE":
                self.boot_s = m.time_boot_ms * 1e-3
                tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(m.roll) * math.cos(m.pitch)))))
                self.samples.append((self.boot_s, tilt, self.true_height_m, self.armed, self.main_mode,
                                     self.sub_mode, self.landed_state, self.height_m))

    def wait(self, cond, timeout_s: float) -> bool:
        """Wait (bounded, wall clock) until cond(self) holds, read under the lock."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            with self.lock:
                if cond(self):
                    return True
            time.sleep(0.05)
        return False


def _reader(proc, out: list) -> threading.Thread:
    def run():
        for ln in proc.stdout:
            out.append(ln)
    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def test_kill_9_of_the_companion_in_flight_px4_lands_or_holds_level(px4_build, tmp_path):
    fw = harness.start_px4(px4_build, tmp_path / "px4")
    proc = None
    out: list = []
    try:
        with GcsWatcher(fw.instance) as w:
            assert w.wait(lambda s: s.boot_s is not None and s.height_m is not None and s.true_height_m is not None,
                          20.0), "no telemetry on the GCS link"
            time.sleep(SETTLE_S)                 # EKF2's height settles after 'Ready for takeoff'
            cmd = [sys.executable, "-u", "-m", "flightctl", "--connect", fw.url, "--output", "rates", *VEHICLE,
                   "--no-record"]
            proc = subprocess.Popen(cmd, cwd=harness.REPO, env=dict(os.environ, PYTHONPATH=str(harness.REPO)),
                                    stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                    start_new_session=True)
            reader = _reader(proc, out)
            # airborne by SIH's truth too, not only by PX4's estimate (which wanders 0.1-0.47 m against it)
            flying = w.wait(lambda s: s.armed and s.main_mode == OFFBOARD_MAIN_MODE and (s.height_m or 0.0) > AIRBORNE_M
                            and (s.true_height_m or 0.0) > AIRBORNE_M, 120.0)
            assert flying, "the companion never flew the vehicle in OFFBOARD:\n" + "".join(out)[-3000:]
            with w.lock:
                t_air = w.boot_s
            assert w.wait(lambda s: s.boot_s >= t_air + KILL_AFTER_S and (s.true_height_m or 0.0) > AIRBORNE_M,
                          30.0), "".join(out)[-3000:]
            assert proc.poll() is None, "".join(out)[-3000:]         # still flying its mission when killed
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
            with w.lock:
                t_kill, h_kill = w.boot_s, w.true_height_m
            done = w.wait(lambda s: s.boot_s >= t_kill + WATCH_S or (s.armed is False and s.landed_state == 1),
                          3 * WATCH_S + 30.0)
            assert done, "PX4's clock stopped"
            time.sleep(1.0)                      # a last second of telemetry
            with w.lock:
                after = [r for r in w.samples if r[0] >= t_kill]
                texts = list(w.texts)
            reader.join(5.0)
    finally:
        if proc is not None and proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
        if proc is not None:
            proc.stdout.close()
        fw.stop()
    assert not fw.alive() and proc.poll() is not None

    assert h_kill is not None and h_kill > AIRBORNE_M, h_kill
    # flightctl set PX4's offboard-loss timeout short and read it back (with the default 1 s a held rate
    # setpoint rolled the bundled PX4's measured rate model past 90 deg)
    assert any("PX4 COM_OF_LOSS_T 0.3 s (read back)" in ln for ln in out), "".join(out)[-3000:]
    assert len(after) > 100, len(after)
    peak_tilt = max(r[1] for r in after)
    assert peak_tilt < 45.0, (peak_tilt, texts)                     # never tipped over
    assert not any("rash" in t or "free fall" in t.lower() for t in texts), texts
    left = [r for r in after if r[4] != OFFBOARD_MAIN_MODE]
    assert left, "PX4 never left OFFBOARD after the companion died"
    assert left[0][0] - t_kill < 5.0, left[0][0] - t_kill          # its offboard-loss failsafe took over
    disarmed = [r for r in after if r[3] is False]
    print(f"killed {h_kill:.2f} m up; peak tilt after the kill {peak_tilt:.1f} deg; OFFBOARD left after "
          f"{left[0][0] - t_kill:.2f} s (mode {left[0][4]}.{left[0][5]}); "
          + (f"disarmed on the ground after {disarmed[0][0] - t_kill:.1f} s" if disarmed else "holding"))
    if disarmed:                               # landed: disarmed on the ground (MAV_LANDED_STATE_ON_GROUND, truly)
        first = disarmed[0]
        assert first[6] == 1 and abs(first[2] or 0.0) < 0.3 and after[-1][3] is False, (first, texts)
    else:                                      # or holding: armed, level and in the air, in a mode of PX4's own
        end = [r for r in after if r[0] >= after[-1][0] - 1.0]
        assert all(r[4] != OFFBOARD_MAIN_MODE and r[1] < 10.0 and (r[2] or 0.0) > AIRBORNE_M for r in end), \
            (end[-1], texts)
