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


class BackgroundProbe:
    """The probe (``python -m tests.conformance.probe``) run in a subprocess against ``url``, so that the
    imitation is probed while the firmware is: the two sessions are independent, and each takes about a
    minute of real time. :meth:`result` waits for its facts; :meth:`stop` ends it if it still runs."""

    def __init__(self, url: str, personality: str, json_path, log_path) -> None:
        self.json_path, self.log_path = json_path, log_path
        env = dict(os.environ, PYTHONPATH=str(harness.REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        self._log = open(log_path, "wb")
        self.proc = subprocess.Popen([sys.executable, "-m", "tests.conformance.probe", "--connect", url,
                                      "--autopilot", personality, "--json", str(json_path), "-v"],
                                     cwd=harness.REPO, env=env, stdin=subprocess.DEVNULL, stdout=self._log,
                                     stderr=subprocess.STDOUT, start_new_session=True)

    def result(self, timeout_s: float = 300.0) -> dict:
        """The facts (RuntimeError with the probe's last output when it failed or timed out)."""
        import json

        try:
            rc = self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.stop()
            rc = None
        if rc != 0:
            tail = open(self.log_path, errors="replace").read()[-3000:]
            raise RuntimeError(f"the probe of {self.json_path.stem} ended with {rc}:\n{tail}")
        return json.loads(open(self.json_path).read())

    def stop(self) -> None:
        try:
            if self.proc.poll() is None:
                os.killpg(self.proc.pid, 15)
                try:
                    self.proc.wait(5)
                except subprocess.TimeoutExpired:
                    os.killpg(self.proc.pid, 9)
                    self.proc.wait(5)
        except ProcessLookupError:
            pass
        finally:
            self._log.close()
