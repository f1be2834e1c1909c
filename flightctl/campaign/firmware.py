"""Real PX4 SIH for campaign runs of kind ``firmware``: find the build, start one instance on an instance
number no other process on this machine holds, stop it.

Where the build is found, first match wins:

- ``FLIGHTCTL_PX4_BIN``: the ``px4`` binary of a ``make px4_sitl_default`` build; its ROMFS is
  ``FLIGHTCTL_PX4_ETC``, else ``<bin>/../etc``;
- ``FLIGHTCTL_FIRMWARE_DIR``: a folder holding ``px4-sih/bin/px4`` and ``px4-sih/etc``.

Instance numbers: each instance holds an ``flock`` on ``/tmp/flightctl-fw-px4-<n>.lock`` for its lifetime
(the lock the firmware tests take too), so two workers, two campaigns or a campaign and a test run never share
ports. PX4 instance n sends its onboard (offboard-API) link to UDP 14540+n, where the companion listens.
"""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from flightctl.io import clock

__all__ = ["Px4Build", "find_px4", "missing_px4", "InstanceLock", "Px4Instance", "start_px4", "MAX_INSTANCES"]

MAX_INSTANCES = 16


@dataclass(frozen=True)
class Px4Build:
    """A PX4 SITL build: the ``px4`` binary and its ROMFS ``etc`` folder."""

    bin: Path
    etc: Path


def find_px4(environ=None) -> Px4Build | None:
    """The PX4 SITL build named by the environment (module docstring), or None. ``environ``: a mapping
    (default ``os.environ``)."""
    env = os.environ if environ is None else environ
    if env.get("FLIGHTCTL_PX4_BIN"):
        b = Path(env["FLIGHTCTL_PX4_BIN"])
        etc = Path(env.get("FLIGHTCTL_PX4_ETC") or b.parent.parent / "etc")
        return Px4Build(b, etc) if b.is_file() and etc.is_dir() else None
    if env.get("FLIGHTCTL_FIRMWARE_DIR"):
        d = Path(env["FLIGHTCTL_FIRMWARE_DIR"])
        b, etc = d / "px4-sih" / "bin" / "px4", d / "px4-sih" / "etc"
        if b.is_file() and etc.is_dir():
            return Px4Build(b, etc)
    return None


def missing_px4() -> str:
    """What to set when no PX4 build is found (one line)."""
    return ("kind firmware flies real PX4 SIH, and no build was found: set FLIGHTCTL_FIRMWARE_DIR to a folder "
            "holding px4-sih/bin/px4 and px4-sih/etc, or FLIGHTCTL_PX4_BIN to a px4 binary")


class InstanceLock:
    """An instance number held by this process until :meth:`release` (an flock on a file in /tmp)."""

    def __init__(self, kind: str = "px4", first: int = 0) -> None:
        for n in range(first, MAX_INSTANCES):
            f = open(f"/tmp/flightctl-fw-{kind}-{n}.lock", "w")
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                f.close()
                continue
            self.n, self._f = n, f
            return
        raise RuntimeError(f"no free {kind} instance number below {MAX_INSTANCES}")

    def release(self) -> None:
        """Give the number back (idempotent)."""
        if self._f is not None:
            self._f.close()
            self._f = None


def stop_process_group(proc: subprocess.Popen, grace_s: float = 2.0) -> None:
    """SIGTERM to the process group ``proc`` leads (started with ``start_new_session``), SIGKILL after
    ``grace_s`` [s]; nothing if it has already exited."""
    try:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(5.0)
    except ProcessLookupError:
        pass


@dataclass
class Px4Instance:
    """A running PX4 SIH: its process, instance number, work folder, the URL the companion listens on and its
    console output."""

    instance: int
    proc: subprocess.Popen
    workdir: Path
    url: str
    log_path: Path
    lock: InstanceLock | None = None

    def log(self) -> str:
        """Everything PX4 printed so far."""
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def alive(self) -> bool:
        """Whether the process still runs."""
        return self.proc.poll() is None

    def stop(self) -> None:
        """SIGTERM to its process group, SIGKILL after 2 s; releases the instance number (idempotent)."""
        try:
            stop_process_group(self.proc)
        finally:
            if self.lock is not None:
                self.lock.release()
                self.lock = None

    def __enter__(self) -> "Px4Instance":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def px4_bin_dir(build: Px4Build, bin_dir: Path) -> Path:
    """A bin folder of PX4's command links (px4-param, px4-commander, ...) pointing at ``build.bin``; returns
    its ``px4``. PX4's start-up script runs each module as ``px4-<name>``, a link to the binary; a build copied
    without its links fails with "px4-param: Permission denied", so the links are made afresh per instance."""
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


def start_px4(build: Px4Build, workdir: Path | None = None, model: str = "sihsim_quadx",
              ready_timeout_s: float = 30.0) -> Px4Instance:
    """Start PX4 SIH on a free instance number and return once its console says ``Ready for takeoff``
    (TimeoutError with the console's tail otherwise; the instance is then stopped)."""
    lock = InstanceLock("px4")
    n = lock.n
    wd = Path(workdir or tempfile.mkdtemp(prefix=f"px4-sih-{n}-"))
    wd.mkdir(parents=True, exist_ok=True)
    log_path = wd / "console.log"
    px4 = px4_bin_dir(build, wd / "bin")
    env = dict(os.environ, PX4_SIM_MODEL=model, PX4_SIMULATOR="sihsim")
    try:
        with open(log_path, "wb") as log:
            proc = subprocess.Popen([str(px4), "-d", "-i", str(n), str(build.etc)], cwd=wd, env=env,
                                    stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                    start_new_session=True)
    except BaseException:
        lock.release()
        raise
    fw = Px4Instance(n, proc, wd, f"udpin:127.0.0.1:{14540 + n}", log_path, lock)
    try:
        t_end = clock.monotonic() + ready_timeout_s
        while "Ready for takeoff" not in fw.log():
            if not fw.alive():
                raise RuntimeError(f"PX4 instance {n} exited ({proc.returncode}):\n{fw.log()[-2000:]}")
            if clock.monotonic() > t_end:
                raise TimeoutError(f"PX4 instance {n}: not ready within {ready_timeout_s} s:\n{fw.log()[-2000:]}")
            clock.sleep(0.1)
    except BaseException:
        fw.stop()
        raise
    return fw
