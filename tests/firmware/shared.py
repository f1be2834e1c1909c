"""One ArduCopter SITL for the whole test session, lent to each test that flies it and put back between them.

ArduCopter needs about 40 s from start until it can arm (EKF3 using GPS); the conformance probe, the flights of
test_arducopter_flight.py and identify each booted their own. Here one instance serves them all
(:class:`SharedArduCopter`), and each user gets it through :meth:`SharedArduCopter.lease`, which first puts it
back as it booted, so the tests stay independent of each other and of their order:

- **disarmed and on the ground**: an armed vehicle is landed in LAND (ArduCopter disarms on touchdown), and
  disarmed by force only once it reports ON_GROUND;
- **the boot mode** (STABILIZE);
- **the parameters as they booted**: the whole list is read at boot and again at each lease, and every value a
  user changed is written back (flightctl sets GUID_OPTIONS, GUID_TIMEOUT and ATC_ANGLE_BOOST; ArduCopter
  learns MOT_THST_HOVER in flight). Values the firmware itself keeps up to date are left alone
  (:data:`FIRMWARE_OWNED`);
- **a fresh link** on SERIAL0: stream rates asked for on a port outlive the connection that asked, so every
  stream a user started there is set back to its default (SET_MESSAGE_INTERVAL 0) until SERIAL0 sends what it
  sent at boot; a previous user's connection must be gone (SITL's TCP port serves one client);
- **level and armable**: SYS_STATUS pre-arm checks pass and a local position comes.

What cannot be put back is said: the vehicle stands where the previous user landed it (home moves to it on the
next arming), facing where it landed. When the reset cannot verify all of the above (a crash, a hung
process), the instance is stopped and a fresh one booted.

The pool watches and resets over SERIAL2 (TCP 5763 + 10·n), which no test uses; SERIAL1 is on a socat pty
pair when socat is installed (the serial-line flight), else on TCP as ArduCopter's default.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from tests.firmware import harness

#: ArduCopter's boot mode (STABILIZE) and LAND
STABILIZE, LAND = 0, 9
#: parameters the firmware itself writes while it runs (counters, calibrations taken at boot and at arming):
#: putting them back would undo the firmware's own bookkeeping, not a test's change
FIRMWARE_OWNED = ("STAT_", "BARO1_GND_PRESS", "BARO2_GND_PRESS", "BARO3_GND_PRESS", "STAT_BOOTCNT")
#: messages sent on events, not as a stream (they may come on SERIAL0 without anyone asking)
EVENT_MESSAGES = frozenset({"HEARTBEAT", "STATUSTEXT", "PARAM_VALUE", "COMMAND_ACK", "TIMESYNC",
                            "MESSAGE_INTERVAL", "AUTOPILOT_VERSION", "AVAILABLE_MODES", "BAD_DATA"})
#: the messages flightctl, the probe and identify ask for by SET_MESSAGE_INTERVAL (HEARTBEAT: the probe's 2 Hz)
KNOWN_STREAM_IDS = (0, 1, 24, 29, 30, 31, 32, 33, 65, 74, 83, 105, 111, 116, 141, 147, 245)
MAV_SYS_STATUS_PREARM_CHECK = 0x10000000
MAV_LANDED_STATE_ON_GROUND = 1


class ResetFailed(RuntimeError):
    """The instance could not be put back as it booted (it is then restarted)."""


@dataclass
class LeaseRecord:
    """What one lease found and did: its cost [s] and what it put back (for the logs and the docs' figures)."""

    seconds: float
    restarted: bool
    landed: bool = False
    params_restored: dict = field(default_factory=dict)
    streams_reset: list = field(default_factory=list)


def _connect(url: str, timeout_s: float, source_system: int = 250):
    """A pymavlink connection to ``url`` that has heard the autopilot's heartbeat (raises ResetFailed)."""
    from pymavlink import mavutil

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            m = mavutil.mavlink_connection(url, source_system=source_system, source_component=190,
                                           autoreconnect=False)
            break
        except OSError as e:
            if time.monotonic() > deadline:
                raise ResetFailed(f"cannot connect to {url}: {e}") from None
            time.sleep(0.5)
    hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=max(1.0, deadline - time.monotonic()))
    while hb is not None and hb.get_srcComponent() != 1:
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0)
    if hb is None:
        m.close()
        raise ResetFailed(f"no heartbeat on {url} within {timeout_s:.0f} s")
    m.target_system, m.target_component = hb.get_srcSystem(), 1
    return m


def _heartbeat(m, timeout_s: float = 3.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=max(0.05, deadline - time.monotonic()))
        if hb is not None and hb.get_srcComponent() == 1:
            return hb
    raise ResetFailed("no heartbeat within 3 s")


def read_params(m, timeout_s: float = 30.0) -> dict:
    """Every parameter of the autopilot on connection ``m``: name -> (value, MAV_PARAM_TYPE)."""
    params, count, idx = {}, None, {}
    m.mav.param_request_list_send(m.target_system, m.target_component)
    deadline = time.monotonic() + timeout_s
    last = time.monotonic()
    while time.monotonic() < deadline:
        msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        now = time.monotonic()
        if msg is not None:
            params[msg.param_id] = (msg.param_value, msg.param_type)
            idx[msg.param_index] = msg.param_id
            count, last = msg.param_count, now
            if len(idx) >= count:
                return params
        elif count is not None and now - last > 1.0:
            for i in set(range(count)) - set(idx):          # ask for the ones lost, by index
                m.mav.param_request_read_send(m.target_system, m.target_component, b"", i)
            last = now
    raise ResetFailed(f"parameter list incomplete: {len(idx)} of {count} in {timeout_s:.0f} s")


def _firmware_owned(name: str) -> bool:
    return any(name.startswith(p) for p in FIRMWARE_OWNED)


def param_changes(boot: dict, now: dict) -> dict:
    """The parameters whose value differs from ``boot`` (name -> (boot value, type, value now)), leaving out
    those of :data:`FIRMWARE_OWNED`. Pure."""
    out = {}
    for name, (v0, t0) in boot.items():
        if _firmware_owned(name) or name not in now:
            continue
        if now[name][0] != v0:
            out[name] = (v0, t0, now[name][0])
    return out


def stream_types(m, seconds: float) -> dict:
    """The streams on ``m``: message types (event messages left out) that arrive at least twice within
    ``seconds``, as type -> message id (one message is an event: HOME_POSITION when home is set)."""
    seen, ids = {}, {}
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        msg = m.recv_match(blocking=True, timeout=0.1)
        if msg is not None and msg.get_type() not in EVENT_MESSAGES and msg.get_srcComponent() == 1:
            seen[msg.get_type()] = seen.get(msg.get_type(), 0) + 1
            ids[msg.get_type()] = msg.get_msgId()
    return {t: ids[t] for t, n in seen.items() if n >= 2}


def _drain(m, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        m.recv_match(blocking=True, timeout=0.05)


class SharedArduCopter:
    """The session's ArduCopter SITL (see the module docstring). :meth:`start` boots it without waiting,
    :meth:`lease` waits until it can arm and puts it back as it booted, :meth:`stop` ends it."""

    def __init__(self, build: harness.ArduCopterBuild, workdir: Path, serial1_pty: Path | None = None,
                 log=None) -> None:
        self.build, self.workdir, self.serial1_pty = build, Path(workdir), serial1_pty
        self.fw: harness.FirmwareProcess | None = None
        self.boot_params: dict | None = None
        self.boot_streams: dict | None = None
        self.started_at = None
        self.boot_s = None                # start to armable [s], of the newest boot
        self.boots = 0
        self.leases: list = []
        self._log = log or (lambda text: print(f"shared arducopter: {text}", file=sys.stderr))

    # ---- life ----------------------------------------------------------------------------------------------
    def start(self) -> None:
        """Start the instance if none runs (returns once the process serves its TCP ports)."""
        if self.fw is not None and self.fw.alive():
            return
        self.stop()
        extra = ("--serial1", f"uart:{self.serial1_pty}:921600") if self.serial1_pty else ()
        self.boots += 1
        wd = self.workdir / f"boot{self.boots}"
        self.fw = harness.start_arducopter(self.build, wd, extra_args=extra)
        self.started_at = time.monotonic()
        self.boot_params = self.boot_streams = None
        self._log(f"instance {self.fw.instance} started (boot {self.boots}) in {wd}")

    def stop(self) -> None:
        if self.fw is not None:
            self.fw.stop()
            assert not self.fw.alive()
            self.fw = None

    def _booted(self) -> None:
        """Wait until the new instance can arm; take its boot state (parameters, SERIAL0's streams)."""
        from tests.firmware.arducopter import wait_armable

        wait_armable(self.fw.extra["serial2_url"], 120.0)
        self.boot_s = time.monotonic() - self.started_at
        m = _connect(self.fw.extra["serial2_url"], 20.0)
        try:
            self.boot_params = read_params(m)
        finally:
            m.close()
        m = _connect(self.fw.url, 20.0, source_system=251)
        try:
            self.boot_streams = stream_types(m, 2.0)
        finally:
            m.close()
        self._log(f"armable {self.boot_s:.1f} s after start; {len(self.boot_params)} parameters; SERIAL0 sends "
                  f"{sorted(self.boot_streams) or 'no stream'} at boot")

    # ---- lending -------------------------------------------------------------------------------------------
    def lease(self) -> harness.FirmwareProcess:
        """The instance, disarmed on the ground in STABILIZE with its boot parameters and SERIAL0's boot
        streams, armable; a fresh instance when it cannot be put back so."""
        t0 = time.monotonic()
        self.start()
        restarted = False
        if self.boot_params is None:
            self._booted()
            rec = LeaseRecord(0.0, restarted=False)
        else:
            try:
                rec = self.reset()
            except ResetFailed as e:
                self._log(f"reset failed ({e}): a fresh instance")
                self.stop()
                self.start()
                self._booted()
                rec, restarted = LeaseRecord(0.0, restarted=True), True
        rec.seconds, rec.restarted = time.monotonic() - t0, restarted
        self.leases.append(rec)
        self._log(f"lease {len(self.leases)}: {rec.seconds:.1f} s" + (" (restarted)" if restarted else "")
                  + (f"; landed" if rec.landed else "")
                  + (f"; parameters put back: {sorted(rec.params_restored)}" if rec.params_restored else "")
                  + (f"; SERIAL0 streams reset: {rec.streams_reset}" if rec.streams_reset else ""))
        return self.fw

    def reset(self) -> LeaseRecord:
        """Put the running instance back as it booted (see the module docstring); raises ResetFailed."""
        if not self.fw.alive():
            raise ResetFailed(f"the process exited with {self.fw.proc.returncode}")
        rec = LeaseRecord(0.0, restarted=False)
        m = _connect(self.fw.extra["serial2_url"], 10.0)
        try:
            rec.landed = self._disarm_on_ground(m)
            self._set_mode(m, STABILIZE)
            now = read_params(m)
            changed = param_changes(self.boot_params, now)
            for name, (v0, ptype, _) in changed.items():
                self._set_param(m, name, v0, ptype)
            rec.params_restored = {n: (v, v0) for n, (v0, _, v) in changed.items()}
            self._check_ready(m)
        finally:
            m.close()
        rec.streams_reset = self._reset_streams()
        return rec

    def _disarm_on_ground(self, m) -> bool:
        """Disarmed, on the ground. Returns whether it had to land the vehicle."""
        hb = _heartbeat(m)
        if not hb.base_mode & 128:
            return False
        self._set_mode(m, LAND)
        deadline = time.monotonic() + 60.0
        landed = None
        for mid in (245,):                      # EXTENDED_SYS_STATE at 5 Hz on the watch port
            m.mav.command_long_send(m.target_system, 1, 511, 0, mid, 200_000, 0, 0, 0, 0, 0)
        while time.monotonic() < deadline:
            msg = m.recv_match(type=["HEARTBEAT", "EXTENDED_SYS_STATE"], blocking=True, timeout=1.0)
            if msg is None:
                continue
            if msg.get_type() == "EXTENDED_SYS_STATE":
                landed = msg.landed_state
            elif msg.get_srcComponent() == 1 and not msg.base_mode & 128:
                return True
            if landed == MAV_LANDED_STATE_ON_GROUND and time.monotonic() > deadline - 50.0:
                # on the ground for 10 s and still armed (e.g. GUIDED_NOGPS at idle): disarm
                m.mav.command_long_send(m.target_system, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0)
        raise ResetFailed("still armed 60 s after LAND")

    def _set_mode(self, m, mode: int) -> None:
        for _ in range(5):
            m.mav.command_long_send(m.target_system, 1, 176, 0, 1, mode, 0, 0, 0, 0, 0)
            end = time.monotonic() + 1.5
            while time.monotonic() < end:
                hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
                if hb is not None and hb.get_srcComponent() == 1 and hb.custom_mode == mode:
                    return
        raise ResetFailed(f"mode {mode} not confirmed")

    def _set_param(self, m, name: str, value: float, ptype: int) -> None:
        for _ in range(5):
            m.mav.param_set_send(m.target_system, 1, name.encode(), value, ptype)
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                pv = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.3)
                if pv is not None and pv.param_id == name and pv.param_value == value:
                    return
        raise ResetFailed(f"{name} not put back to {value}")

    def _check_ready(self, m) -> None:
        """Disarmed, STABILIZE, ON_GROUND, level within 5 deg, pre-arm checks passing, a local position."""
        import math

        for mid, us in ((1, 200_000), (30, 100_000), (32, 200_000), (245, 200_000)):
            m.mav.command_long_send(m.target_system, 1, 511, 0, mid, us, 0, 0, 0, 0, 0)
        got = {}
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and len(got) < 5:
            msg = m.recv_match(type=["HEARTBEAT", "SYS_STATUS", "ATTITUDE", "LOCAL_POSITION_NED",
                                     "EXTENDED_SYS_STATE"], blocking=True, timeout=0.5)
            if msg is None or msg.get_srcComponent() != 1:
                continue
            k = msg.get_type()
            if k == "HEARTBEAT":
                if msg.base_mode & 128 or msg.custom_mode != STABILIZE:
                    raise ResetFailed(f"heartbeat base_mode {msg.base_mode} mode {msg.custom_mode}")
            elif k == "SYS_STATUS":
                if not (msg.onboard_control_sensors_health & MAV_SYS_STATUS_PREARM_CHECK):
                    continue                        # pre-arm may pass a moment later
            elif k == "ATTITUDE":
                if max(abs(math.degrees(msg.roll)), abs(math.degrees(msg.pitch))) > 5.0:
                    raise ResetFailed(f"not level: roll {math.degrees(msg.roll):.0f}, pitch "
                                      f"{math.degrees(msg.pitch):.0f} deg")
            elif k == "EXTENDED_SYS_STATE" and msg.landed_state != MAV_LANDED_STATE_ON_GROUND:
                continue
            got[k] = True
        if len(got) < 5:
            raise ResetFailed(f"not ready within 10 s: only {sorted(got)}")

    def _reset_streams(self) -> list:
        """SERIAL0 sends what it sent at boot: every stream the tests ask for (:data:`KNOWN_STREAM_IDS`) and any
        other one seen is set back to its default, without relying on seeing it (ArduCopter can pause its
        streams for seconds, e.g. after a REQUEST_MESSAGE for AVAILABLE_MODES); then SERIAL0 is watched for
        2 s: no stream beyond the boot ones, and the heartbeat at its boot rate (the probe asks for 2 Hz)."""
        m = _connect(self.fw.url, 10.0, source_system=251)
        try:
            seen = {t: i for t, i in stream_types(m, 1.0).items() if t not in self.boot_streams}
            for _ in range(3):
                for mid in sorted(set(KNOWN_STREAM_IDS) | set(seen.values())):
                    m.mav.command_long_send(m.target_system, 1, 511, 0, mid, 0, 0, 0, 0, 0, 0)
                _drain(m, 0.5)                      # what was on its way before the requests
                extra, hbs = self._watch(m, 2.0)
                if not extra and hbs <= 3:
                    return sorted(seen)
                seen.update(extra)
            raise ResetFailed(f"SERIAL0 still streams {sorted(extra)}, {hbs} heartbeats in 2 s")
        finally:
            m.close()

    def _watch(self, m, seconds: float) -> tuple:
        """(streams on ``m`` beyond the boot ones, heartbeats from the autopilot) within ``seconds``."""
        counts, ids, hbs = {}, {}, 0
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            msg = m.recv_match(blocking=True, timeout=0.1)
            if msg is None or msg.get_srcComponent() != 1:
                continue
            t = msg.get_type()
            if t == "HEARTBEAT":
                hbs += 1
            elif t not in EVENT_MESSAGES and t not in self.boot_streams:
                counts[t] = counts.get(t, 0) + 1
                ids[t] = msg.get_msgId()
        return {t: ids[t] for t, n in counts.items() if n >= 2}, hbs


# ---- the pytest side -----------------------------------------------------------------------------------
def serial_pty_pair(d: Path):
    """Start a socat pty pair in ``d`` (``fc`` for the firmware, ``companion`` for flightctl); returns
    (process, fc path, companion path), or None without socat."""
    if shutil.which("socat") is None:
        return None
    a, b = d / "fc", d / "companion"
    proc = subprocess.Popen(["socat", f"pty,raw,echo=0,link={a}", f"pty,raw,echo=0,link={b}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 10
    while not (a.exists() and b.exists()):
        if time.monotonic() > deadline or proc.poll() is not None:
            stop_process(proc)
            raise RuntimeError("socat did not make its pty pair")
        time.sleep(0.05)
    return proc, a, b


def stop_process(proc) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def lease_log(pool: SharedArduCopter) -> str:
    """One line of the pool's figures: boots, boot time, each lease's cost."""
    costs = ", ".join(f"{r.seconds:.1f}" for r in pool.leases)
    return (f"{pool.boots} boot(s), armable {pool.boot_s:.1f} s after start; {len(pool.leases)} lease(s) "
            f"taking {costs} s") if pool.boot_s is not None else f"{pool.boots} boot(s)"


def fresh_each_lease() -> bool:
    """``FLIGHTCTL_FW_FRESH=1``: every lease boots a fresh instance (to check that a test passes on its own boot,
    at the old cost)."""
    return os.environ.get("FLIGHTCTL_FW_FRESH", "") == "1"


POOL_USER = "arducopter_pool"


@pytest.fixture(scope="session")
def arducopter_pty(tmp_path_factory):
    """The socat pty pair of the serial-line flight, (firmware end, companion end), or None without socat."""
    pair = serial_pty_pair(tmp_path_factory.mktemp("pty"))
    if pair is None:
        yield None
        return
    proc, a, b = pair
    try:
        yield a, b
    finally:
        stop_process(proc)


@pytest.fixture(scope="session")
def arducopter_pool(request, tmp_path_factory):
    """The session's :class:`SharedArduCopter` (not started yet), or None without a build; stopped after the
    last test that uses it (:func:`pytest_runtest_teardown`) or at the end of the session."""
    build = harness.find_arducopter()
    if build is None:
        yield None
        return
    pty = request.getfixturevalue("arducopter_pty")
    pool = SharedArduCopter(build, tmp_path_factory.mktemp("arducopter-shared"), pty[0] if pty else None)
    users = [it.nodeid for it in request.session.items if POOL_USER in getattr(it, "fixturenames", ())]
    request.config._flightctl_pool = (pool, users[-1] if users else None)
    try:
        yield pool
    finally:
        pool.stop()
        pool._log(lease_log(pool))


@pytest.fixture
def arducopter(arducopter_pool):
    """The session's ArduCopter, put back as it booted and armable (see :meth:`SharedArduCopter.lease`)."""
    if arducopter_pool is None:
        pytest.skip(harness.missing_reason("arducopter"))
    if fresh_each_lease() and arducopter_pool.leases:
        arducopter_pool.stop()
    return arducopter_pool.lease()


def pytest_runtest_teardown(item, nextitem):
    """Stop the shared ArduCopter once its last user has run (not at the session's end: it would take a share of
    the CPU through the rest of the suite)."""
    pool, last = getattr(item.config, "_flightctl_pool", (None, None))
    if pool is not None and item.nodeid == last:
        pool.stop()
