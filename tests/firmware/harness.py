"""Real autopilot firmware for tests: find it, start an instance on free ports, stop it.

Where the firmware is found, first match wins:

- ``FLIGHTCTL_PX4_BIN`` (the ``px4`` binary of a ``make px4_sitl_default`` build; its ROMFS is
  ``FLIGHTCTL_PX4_ETC``, else ``<bin>/../etc``) and ``FLIGHTCTL_ARDUCOPTER_BIN`` (the ``arducopter``
  binary of ``./waf copter``; its defaults file is ``FLIGHTCTL_ARDUCOPTER_DEFAULTS``, else
  ``copter.parm`` beside the binary);
- ``FLIGHTCTL_FIRMWARE_DIR``: a folder holding ``px4-sih/bin/px4``, ``px4-sih/etc`` and
  ``arducopter/arducopter`` (+ ``copter.parm``);
- ``../shared/firmware`` beside the checkout (CI has it).

When none holds, :func:`find_px4` / :func:`find_arducopter` return ``None`` and the tests skip with the
reason :func:`missing_reason` gives.

Instances: each started instance takes an instance number that no other process on this machine holds
(an ``flock`` on ``/tmp/flightctl-fw-<kind>-<n>.lock``), so several test runs side by side never share
ports. PX4 instance n sends its offboard link to UDP 14540+n; ArduCopter instance n serves MAVLink on
TCP 5760+10·n (serial0), 5762+10·n (serial1, unless it is given a UART) and 5763+10·n (serial2).
"""

from __future__ import annotations

import os
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from flightctl.campaign.firmware import InstanceLock, stop_process_group

REPO = Path(__file__).resolve().parents[2]
SHARED = REPO.parent / "shared" / "firmware"


@dataclass(frozen=True)
class Px4Build:
    """A PX4 SITL build: the ``px4`` binary and its ROMFS ``etc`` folder."""

    bin: Path
    etc: Path


@dataclass(frozen=True)
class ArduCopterBuild:
    """An ArduCopter SITL build: the ``arducopter`` binary and its defaults (.parm) file."""

    bin: Path
    defaults: Path | None


def _dirs() -> list[Path]:
    out = []
    if os.environ.get("FLIGHTCTL_FIRMWARE_DIR"):
        out.append(Path(os.environ["FLIGHTCTL_FIRMWARE_DIR"]))
    out.append(SHARED)
    return out


def find_px4() -> Px4Build | None:
    """The PX4 SITL build to test against, or None (see the module docstring for the search order)."""
    env = os.environ.get("FLIGHTCTL_PX4_BIN")
    if env:
        b = Path(env)
        etc = Path(os.environ.get("FLIGHTCTL_PX4_ETC", b.parent.parent / "etc"))
        return Px4Build(b, etc) if b.is_file() and etc.is_dir() else None
    for d in _dirs():
        b, etc = d / "px4-sih" / "bin" / "px4", d / "px4-sih" / "etc"
        if b.is_file() and etc.is_dir():
            return Px4Build(b, etc)
    return None


def find_arducopter() -> ArduCopterBuild | None:
    """The ArduCopter SITL build to test against, or None (see the module docstring)."""
    env = os.environ.get("FLIGHTCTL_ARDUCOPTER_BIN")
    if env:
        b = Path(env)
        d = os.environ.get("FLIGHTCTL_ARDUCOPTER_DEFAULTS")
        parm = Path(d) if d else b.parent / "copter.parm"
        return ArduCopterBuild(b, parm if parm.is_file() else None) if b.is_file() else None
    for d in _dirs():
        b = d / "arducopter" / "arducopter"
        if b.is_file():
            parm = d / "arducopter" / "copter.parm"
            return ArduCopterBuild(b, parm if parm.is_file() else None)
    return None


def missing_reason(kind: str) -> str:
    """The skip reason when a firmware is not found."""
    var = {"px4": "FLIGHTCTL_PX4_BIN", "arducopter": "FLIGHTCTL_ARDUCOPTER_BIN"}[kind]
    return (f"no {kind} SITL build: set {var} (or FLIGHTCTL_FIRMWARE_DIR) to your own build; "
            f"{SHARED} does not exist either")


#: the product's instance lock (the same /tmp lock files, so campaigns and tests never collide)
_InstanceLock = InstanceLock


@dataclass
class FirmwareProcess:
    """A running firmware instance: its process, instance number, work dir, the URL flightctl connects to,
    and its console output (``log_path``)."""

    kind: str
    instance: int
    proc: subprocess.Popen
    workdir: Path
    url: str
    log_path: Path
    extra: dict = field(default_factory=dict)
    _lock: _InstanceLock | None = None

    def log(self) -> str:
        """Everything the firmware printed so far."""
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> None:
        """SIGTERM, then SIGKILL after 2 s; releases the instance number."""
        try:
            stop_process_group(self.proc)
        finally:
            if self._lock is not None:
                self._lock.release()
                self._lock = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def _spawn(cmd, cwd: Path, env: dict, log_path: Path) -> subprocess.Popen:
    log = open(log_path, "wb")
    try:
        return subprocess.Popen(cmd, cwd=cwd, env=env, stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)
    finally:
        log.close()


def start_px4(build: Px4Build, workdir: Path | None = None, model: str = "sihsim_quadx",
              ready_timeout_s: float = 30.0) -> FirmwareProcess:
    """Start PX4 SIH on a free instance number and wait for ``Ready for takeoff`` in its console.

    flightctl connects with ``udpin:127.0.0.1:<14540+n>`` (PX4's onboard link sends there).
    """
    lock = _InstanceLock("px4")
    n = lock.n
    wd = Path(workdir or tempfile.mkdtemp(prefix=f"px4-sih-{n}-"))
    wd.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PX4_SIM_MODEL=model, PX4_SIMULATOR="sihsim")
    log_path = wd / "console.log"
    px4 = _px4_bin_dir(build, wd / "bin")
    proc = _spawn([str(px4), "-d", "-i", str(n), str(build.etc)], wd, env, log_path)
    fw = FirmwareProcess("px4", n, proc, wd, f"udpin:127.0.0.1:{14540 + n}", log_path, _lock=lock)
    try:
        _wait_for_text(fw, "Ready for takeoff", ready_timeout_s)
    except BaseException:
        fw.stop()
        raise
    return fw


def _px4_bin_dir(build: Px4Build, bin_dir: Path) -> Path:
    """A bin folder of PX4's command links (px4-param, px4-commander, ...) pointing at ``build.bin``.

    PX4's startup script runs each module as ``px4-<name>``, a link to the px4 binary; a build copied
    without its links (or with them turned into read-only text files) fails with "px4-param: Permission
    denied". Making the links afresh per instance works for any build.
    """
    bin_dir.mkdir(parents=True, exist_ok=True)
    names = {p.name for p in build.bin.parent.iterdir() if p.name.startswith("px4-") and p.name != "px4-alias.sh"}
    for name in names:
        link = bin_dir / name
        if not link.exists():
            link.symlink_to(build.bin)
    alias = build.bin.parent / "px4-alias.sh"
    if alias.is_file() and not (bin_dir / alias.name).exists():
        (bin_dir / alias.name).write_bytes(alias.read_bytes())
    px4 = bin_dir / "px4"
    if not px4.exists():
        px4.symlink_to(build.bin)
    return px4


#: ArduCopter SITL's home: its default site (lat, lon [deg], alt [m]) with the vehicle set down facing east
#: [deg], the paper profile's heading (params/mission.yaml heading_deg 90): the default, 353 deg, makes the first
#: flight of a fresh instance turn 97 deg while it steps north and east, which costs it 0.1-0.3 s of east
#: settling (docs/real-drone.md §10); every later flight starts where the last one landed, facing east.
ARDUCOPTER_HOME = "-35.363261,149.165230,584,90"


def start_arducopter(build: ArduCopterBuild, workdir: Path | None = None, frame: str = "+",
                     extra_args: tuple = (), extra_defaults: tuple = (),
                     home: str | None = ARDUCOPTER_HOME) -> FirmwareProcess:
    """Start ArduCopter SITL on a free instance number (it serves MAVLink on TCP 5760+10·n), at ``home``
    ('lat,lon,alt,heading'; None: the build's default site and heading).

    Returns once the process runs; ArduCopter needs about 40 s more before it is armable (EKF3 using
    GPS): the flight sequence's own pre-arm waits cover that. ``extra_defaults`` are more .parm files,
    loaded after the build's defaults.
    """
    lock = _InstanceLock("arducopter")
    n = lock.n
    wd = Path(workdir or tempfile.mkdtemp(prefix=f"arducopter-{n}-"))
    wd.mkdir(parents=True, exist_ok=True)
    defaults = [str(p) for p in ((build.defaults,) if build.defaults else ()) + tuple(extra_defaults)]
    cmd = [str(build.bin), "--model", frame, "--speedup", "1", f"-I{n}", "-w", "--serial0", "tcp:0"]
    if home:
        cmd += ["--home", home]
    if defaults:
        cmd += ["--defaults", ",".join(defaults)]
    cmd += list(extra_args)
    log_path = wd / "console.log"
    proc = _spawn(cmd, wd, dict(os.environ), log_path)
    fw = FirmwareProcess("arducopter", n, proc, wd, f"tcp:127.0.0.1:{5760 + 10 * n}", log_path, _lock=lock,
                         extra={"serial1_url": f"tcp:127.0.0.1:{5762 + 10 * n}",
                                "serial2_url": f"tcp:127.0.0.1:{5763 + 10 * n}"})
    try:
        _wait_for_text(fw, "bind port", 20.0)  # 'bind port 5760 for SERIAL0': the TCP server is up
    except BaseException:
        fw.stop()
        raise
    return fw


def _wait_for_text(fw: FirmwareProcess, text: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if text in fw.log():
            return
        if not fw.alive():
            raise RuntimeError(f"{fw.kind} exited with {fw.proc.returncode} before '{text}':\n{fw.log()[-2000:]}")
        time.sleep(0.1)
    raise TimeoutError(f"{fw.kind} instance {fw.instance}: no '{text}' within {timeout_s} s:\n{fw.log()[-2000:]}")


def px4_gcs_messages(instance: int, intervals_us: dict, types: list, stop):
    """Messages from PX4 SITL instance ``instance`` on its ground-station link (UDP 18570+n), as a GCS hears
    them: announces itself as MAV_TYPE_GCS every 0.5 s (PX4 then streams to it and sends it STATUSTEXT) and asks
    every 3 s for each ``{message id: interval [us]}``; yields each message of ``types`` (every 0.2 s at most it
    checks ``stop()``, an Event's ``is_set``); closes the link when the caller stops iterating."""
    from pymavlink import mavutil

    c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{18570 + instance}", source_system=250, source_component=190)
    last_hb = last_req = 0.0
    try:
        while not stop():
            now = time.monotonic()
            if now - last_hb > 0.5:
                c.mav.heartbeat_send(6, 8, 0, 0, 4)         # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
                last_hb = now
            if now - last_req > 3.0:                         # (PX4's system id is 1 + instance)
                for msg_id, us in intervals_us.items():
                    c.mav.command_long_send(1 + instance, 1, 511, 0, msg_id, us, 0, 0, 0, 0, 0)
                last_req = now
            m = c.recv_match(type=types, blocking=True, timeout=0.2)
            if m is not None:
                yield m
    finally:
        c.close()
