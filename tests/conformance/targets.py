"""The two sides of a conformance run: the bundled imitation and the real firmware, each started on
free loopback ports and stopped afterwards.

- :func:`imitation` runs ``python -m sitl`` (real-time pacing, as the firmware runs) in a subprocess: the
  PX4 personality sends its onboard stream over UDP (as PX4's port 14540 link does), the ArduPilot
  personality serves TCP (as ArduCopter SITL's serial0 does).
- :func:`firmware` starts PX4 SIH or ArduCopter SITL through ``tests/firmware/harness.py`` (its instance
  locks keep parallel runs off each other's ports) and waits until it can fly.
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import time

from tests.firmware import harness

#: seconds PX4 SIH gets after 'Ready for takeoff' for EKF2 to settle before the probe arms
PX4_SETTLE_S = 5.0
KINDS = {"px4": "px4", "ardupilot": "arducopter"}


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A loopback port free right now (UDP or TCP)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Imitation:
    """A running ``python -m sitl`` process and the URL a probe connects to."""

    def __init__(self, personality: str, log_path=None) -> None:
        self.personality = personality
        if personality == "px4":
            port = free_port()
            args = ["--udp-out", f"127.0.0.1:{port},onboard"]
            self.url = f"udpin:127.0.0.1:{port}"
        else:
            port, sink = free_port(socket.SOCK_STREAM), free_port()
            args = ["--autopilot", "ardupilot", "--tcp", f"127.0.0.1:{port}",
                    "--udp-out", f"127.0.0.1:{sink},normal"]
            self.url = f"tcp:127.0.0.1:{port}"
        env = dict(os.environ, PYTHONPATH=str(harness.REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        self._log = open(log_path, "wb") if log_path else subprocess.DEVNULL
        self.proc = subprocess.Popen([sys.executable, "-m", "sitl", "-q", *args], cwd=harness.REPO, env=env,
                                     stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT,
                                     start_new_session=True)

    def stop(self) -> None:
        """SIGTERM (the SITL exits cleanly on it), SIGKILL after 5 s."""
        try:
            if self.proc.poll() is None:
                self.proc.terminate()
                try:
                    self.proc.wait(5)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait(5)
        finally:
            if self._log is not subprocess.DEVNULL:
                self._log.close()


@contextlib.contextmanager
def imitation(personality: str, log_path=None):
    """The imitation as a context manager; yields the :class:`Imitation` (``.url``)."""
    sim = Imitation(personality, log_path)
    try:
        yield sim
    finally:
        sim.stop()


def find_build(personality: str):
    """The firmware build for a personality, or None (then :func:`harness.missing_reason` says why)."""
    return harness.find_px4() if personality == "px4" else harness.find_arducopter()


def start_firmware(personality: str, build, workdir=None) -> harness.FirmwareProcess:
    """Start the firmware (returns once it runs; :func:`wait_ready` waits until it can fly)."""
    if personality == "px4":
        return harness.start_px4(build, workdir)
    return harness.start_arducopter(build, workdir)


def wait_ready(fw: harness.FirmwareProcess, started_at: float) -> None:
    """Wait until ``fw`` can arm: PX4 gets :data:`PX4_SETTLE_S` after it started; ArduCopter's pre-arm and
    position are watched on its second serial port, so that the probe's port (serial0) stays as it booted."""
    if fw.kind == "px4":
        time.sleep(max(0.0, started_at + PX4_SETTLE_S - time.monotonic()))
    else:
        from tests.firmware.arducopter import wait_armable

        wait_armable(fw.extra["serial1_url"])
