"""The SITL server: UDP (and optional TCP) transport, wall-clock pacing, lockstep, link faults, logging.

This is the only module of ``sitl`` that opens sockets or reads the wall clock. Everything it serves comes
from one :class:`sitl.vehicle.SimVehicle` and one :class:`sitl.endpoint.VehicleEndpoint` per link.

Links (as PX4 SITL): each UDP link binds a local port (default 14580 for the offboard-API link and 18570 for
the ground-station link) and sends to a remote (default 127.0.0.1:14540 and 127.0.0.1:14550). When a
datagram holding at least one valid frame arrives from another address, the remote becomes that address
(PX4 does the same), so clients may use ephemeral ports. A TCP server (``tcp.port``) makes every accepted
connection a link. Sockets bind to 127.0.0.1 when the remote is a loopback address, else to all interfaces.
A serial link (``serial_links``, :mod:`sitl.serialport`) is a byte stream on a UART or a pty, as TCP is.

Pacing: one control period of simulation per ``period / speed`` of wall time (``speed`` 1 = real time);
``speed = 0`` runs as fast as possible. Input is read while waiting; commands are answered at once. A run
that falls more than 0.25 s behind its schedule is re-based (logged), never sped up to catch up.

Lockstep (``lockstep = true``): simulation time advances only when a setpoint arrives. Every
SET_ATTITUDE_TARGET or SET_ACTUATOR_CONTROL_TARGET addressed to the vehicle is applied and then exactly one
control period is simulated; the telemetry due in that period is sent, followed by a
TIMESYNC(tc1 = 0, ts1 = simulation time in ns) that marks the end of the period. Other messages are handled
at the current simulation time as they arrive. Datagrams are processed strictly in arrival order, one
message at a time, so the same seed and the same input sequence give bit-identical output. Once a setpoint
has advanced time, the replies to other messages (COMMAND_ACK, PARAM_VALUE, STATUSTEXT...) are held and sent at
the start of the next period's output, before its telemetry and marker: what a client receives between two
markers then does not depend on how fast this server's thread answered (a client that ticks on the marker would
otherwise see an ACK before or after its tick by chance). A TIMESYNC request is the exception: it is answered at
once, telling the time without advancing it (and releasing whatever was held). A setpoint with
type_mask 0xC7 (attitude, rates and thrust ignored) advances time without being applied or counting as an
offboard proof of life. Link faults are refused in lockstep (a lost setpoint would stall both sides).

In process (``memory_links``): a link may also be a pair of in-memory queues instead of a socket, for a client in
the same process (:class:`sitl.inprocess.InProcessLink`): :meth:`SitlServer.memory_input` hands it a datagram
(processed exactly as one that arrived on a UDP socket) and :meth:`SitlServer.memory_output` returns the
datagrams sent to it since. Nothing then runs in a thread: in lockstep the client's setpoints drive the
simulation. The bytes exchanged are the same as over UDP in lockstep, so an in-process flight and a UDP flight
give identical setpoints (tests/integration/test_inprocess.py).

Faults: :class:`sitl.linkfaults.LinkFaults` on every datagram (uplink on arrival, downlink on sending), in
simulation time; sensor, wind and motor faults live in the vehicle.
"""

from __future__ import annotations

import heapq
import ipaddress
import logging
import selectors
import socket
import threading
import time
from dataclasses import dataclass

from sitl import px4_rules
from sitl.endpoint import SETPOINT_MSG_IDS, VehicleEndpoint
from sitl.linkfaults import LinkFaults
from sitl.vehicle import SimVehicle

__all__ = ["SitlServer", "ServerError", "UdpLinkSpec", "SerialLinkSpec", "signing_timestamp_now"]

logger = logging.getLogger("sitl")

_SIGNING_EPOCH_UNIX_S = 1420070400  # 2015-01-01
_MAX_READS_PER_WAKE = 512
_MSG_TIMESYNC = 111
_TCP_PENDING_LIMIT = 1 << 20


class ServerError(RuntimeError):
    """The server cannot start or run as configured (bad link setup, port in use, lockstep with faults)."""


@dataclass(frozen=True)
class UdpLinkSpec:
    """One UDP link: name, initial remote, local port (0 = any), stream profile ('onboard' or 'normal')."""

    name: str
    remote_host: str
    remote_port: int
    local_port: int = 0
    streams: str = "normal"


@dataclass(frozen=True)
class SerialLinkSpec:
    """One serial link (:mod:`sitl.serialport`): device path, baud rate, stream profile ('onboard' or 'normal')."""

    path: str
    baud: int = 921600
    streams: str = "onboard"


#: link kinds that carry a byte stream (frames may be split between reads), not datagrams
_STREAM_KINDS = ("tcp", "serial")


class _Link:
    __slots__ = ("name", "kind", "sock", "remote", "endpoint", "pending", "send_errors", "recv_errors", "outbox")

    def __init__(self, name: str, kind: str, sock: socket.socket | None, remote, endpoint: VehicleEndpoint) -> None:
        self.name = name
        self.kind = kind            # 'udp' | 'tcp' | 'serial' | 'memory'
        self.sock = sock            # None for a memory link
        self.remote = remote
        self.endpoint = endpoint
        self.pending = bytearray()
        self.send_errors = 0
        self.recv_errors = 0
        self.outbox: list[bytes] = []   # memory link: datagrams sent, not yet taken by the client


def signing_timestamp_now() -> int:
    """MAVLink 2 signing timestamp of the wall clock now: 10 us units since 2015-01-01."""
    return int((max(time.time(), _SIGNING_EPOCH_UNIX_S) - _SIGNING_EPOCH_UNIX_S) * 100_000)


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


class SitlServer:
    """Serve the simulated vehicle over MAVLink (module docstring).

    Parameters
    ----------
    cfg : Config (flightctl.config)
        Whole configuration; ``cfg.sitl`` gives links, pacing, faults.
    speed : float, optional
        Real-time factor (0 = as fast as possible); default ``cfg.sitl.speed``.
    lockstep : bool, optional
        Default ``cfg.sitl.lockstep``.
    duration_s : float, optional
        Stop after this much simulation time [s]; default: run until stopped.
    signing_key : bytes, optional
        32-byte MAVLink 2 key; with it, unsigned or badly signed input is rejected and output is signed.
    seed : int, optional
        Noise seed (default ``cfg.sim.seed``).
    udp_links : sequence of UdpLinkSpec, optional
        Replace the links of ``cfg.sitl.links``.
    memory_links : sequence of (name, stream profile) pairs, optional
        In-memory links for a client in this process (module docstring); stream profile 'onboard' or
        'normal'. With memory links and no ``udp_links``, no socket is opened.
    tcp_port : int, optional
        Replace ``cfg.sitl.tcp.port`` (0 = no TCP server).
    stats_interval_s : float, optional
        Wall-clock interval of the periodic statistics log line [s] (0 = none).

    Attributes
    ----------
    vehicle : SimVehicle
        Created by :meth:`open`.
    udp_ports : dict of str to int
        Local port of each UDP link (after :meth:`open`).
    tcp_port : int
        Listening TCP port (0 if none).
    """

    def __init__(self, cfg, *, speed: float | None = None, lockstep: bool | None = None,
                 duration_s: float | None = None, signing_key: bytes | None = None, seed: int | None = None,
                 udp_links=None, tcp_port: int | None = None, stats_interval_s: float = 10.0,
                 memory_links=(), serial_links=()) -> None:
        self.cfg = cfg
        sitl = cfg.sitl
        self.speed = float(sitl.speed if speed is None else speed)
        if not self.speed >= 0.0:
            raise ServerError(f"speed must be >= 0 (0 = as fast as possible), got {self.speed}")
        self.lockstep = bool(sitl.lockstep if lockstep is None else lockstep)
        self.duration_us = None if duration_s is None else int(round(duration_s * 1e6))
        if signing_key is not None and len(signing_key) != 32:
            raise ServerError("the signing key must have 32 bytes")
        self.signing_key = signing_key
        self.seed = seed
        if udp_links is None:
            udp_links = [UdpLinkSpec(name, link.remote_host, link.remote_port, link.local_port, link.streams)
                         for name, link in sitl.links.items() if link.enabled]
        self.udp_specs = tuple(udp_links)
        self.memory_specs = tuple((str(n), str(p)) for n, p in memory_links)
        self.serial_specs = tuple(serial_links)
        self.tcp_port_requested = sitl.tcp.port if tcp_port is None else int(tcp_port)
        self.stats_interval_s = float(stats_interval_s)
        self.vehicle: SimVehicle | None = None
        self.faults: LinkFaults | None = None
        self.links: list[_Link] = []
        self.udp_ports: dict[str, int] = {}
        self.tcp_port = 0
        self._tcp_listener: socket.socket | None = None
        self._sel: selectors.BaseSelector | None = None
        self._hold_acks = False            # paced PX4: COMMAND_ACKs wait COMMAND_ACK_DELAY_S
        self._pace: list | None = None     # paced: [wall time, simulation time [us]] of the schedule's origin
        self._stop = threading.Event()
        self._up_q: list = []
        self._down_q: list = []
        self._qseq = 0
        self._last_state = None
        self._steps = 0
        self._tcp_count = 0
        self._closed = False

    # ------------------------------------------------------------------------------------------ setup
    def open(self) -> "SitlServer":
        """Create the vehicle and bind the sockets (ServerError if that fails); returns self."""
        if self.vehicle is not None:
            return self
        self.vehicle = SimVehicle(self.cfg, seed=self.seed)
        self.faults = LinkFaults(self.cfg.sitl.faults, self.vehicle.rng_link)
        if self.lockstep and self.faults.active:
            raise ServerError("lockstep needs a fault-free link (uplink/downlink loss, latency, jitter and blackout "
                              "would stall the lockstep); use sensor, wind and motor faults instead")
        if not self.udp_specs and not self.tcp_port_requested and not self.memory_specs and not self.serial_specs:
            raise ServerError("no link to serve: enable a UDP link or set a TCP port")
        self._sel = selectors.DefaultSelector()
        ts = signing_timestamp_now() if self.signing_key is not None else None
        streams = self.cfg.sitl.streams
        try:
            for name, profile in self.memory_specs:
                if profile not in ("onboard", "normal"):
                    raise ServerError(f"memory link {name}: unknown stream profile {profile!r}")
                ep = VehicleEndpoint(self.vehicle, getattr(streams, profile), name=name, signing_key=self.signing_key,
                                     signing_timestamp=ts, signing_link_id=len(self.links))
                self.links.append(_Link(name, "memory", None, None, ep))
            for i, spec in enumerate(self.udp_specs, start=len(self.memory_specs)):
                if spec.streams not in ("onboard", "normal"):
                    raise ServerError(f"UDP link {spec.name}: unknown stream profile {spec.streams!r}")
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                bind_host = "127.0.0.1" if _is_loopback(spec.remote_host) else "0.0.0.0"
                try:
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
                    sock.bind((bind_host, spec.local_port))
                except OSError as exc:
                    sock.close()
                    raise ServerError(f"UDP link {spec.name}: cannot bind {bind_host}:{spec.local_port}: "
                                      f"{exc}") from exc
                sock.setblocking(False)
                ep = VehicleEndpoint(self.vehicle, getattr(streams, spec.streams), name=spec.name,
                                     signing_key=self.signing_key, signing_timestamp=ts, signing_link_id=i)
                link = _Link(spec.name, "udp", sock, (spec.remote_host, spec.remote_port), ep)
                self.links.append(link)
                self.udp_ports[spec.name] = sock.getsockname()[1]
                self._sel.register(sock, selectors.EVENT_READ, link)
            for spec in self.serial_specs:
                self._open_serial(spec, streams, ts)
            if self.tcp_port_requested:
                host = self.cfg.sitl.tcp.host
                lst = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                lst.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                try:
                    lst.bind((host, self.tcp_port_requested))
                    lst.listen(8)
                except OSError as exc:
                    lst.close()
                    raise ServerError(f"TCP: cannot listen on {host}:{self.tcp_port_requested}: {exc}") from exc
                lst.setblocking(False)
                self._tcp_listener = lst
                self.tcp_port = lst.getsockname()[1]
                self._sel.register(lst, selectors.EVENT_READ, None)
        except ServerError:
            self.close()
            raise
        return self

    def _open_serial(self, spec: SerialLinkSpec, streams, signing_ts) -> None:
        from sitl.serialport import SerialPort, SerialPortError

        if spec.streams not in ("onboard", "normal"):
            raise ServerError(f"serial link {spec.path}: unknown stream profile {spec.streams!r}")
        try:
            port = SerialPort(spec.path, spec.baud)
        except SerialPortError as exc:
            raise ServerError(str(exc)) from None
        ep = VehicleEndpoint(self.vehicle, getattr(streams, spec.streams), name=f"serial:{spec.path}",
                             signing_key=self.signing_key, signing_timestamp=signing_ts,
                             signing_link_id=len(self.links))
        link = _Link(ep.name, "serial", port, spec.path, ep)
        self.links.append(link)
        self._sel.register(port, selectors.EVENT_READ, link)

    def close(self) -> None:
        """Close every socket (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for link in self.links:
            if link.sock is not None:
                self._unregister(link.sock)
                link.sock.close()
        if self._tcp_listener is not None:
            self._unregister(self._tcp_listener)
            self._tcp_listener.close()
        if self._sel is not None:
            self._sel.close()

    def _unregister(self, sock) -> None:
        if self._sel is not None and sock.fileno() >= 0:
            try:
                self._sel.unregister(sock)
            except KeyError:  # was never registered (failed setup)
                pass

    def request_stop(self) -> None:
        """Ask :meth:`run` to return (thread- and signal-safe)."""
        self._stop.set()

    def __enter__(self) -> "SitlServer":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.request_stop()
        self.close()

    # ------------------------------------------------------------------------------------------ running
    def run(self) -> None:
        """Serve until :meth:`request_stop` or the duration; closes the sockets on return."""
        self.open()
        self._log_start()
        wall0 = time.monotonic()
        try:
            self._after_step()  # telemetry at t = 0
            if self.lockstep:
                self._run_lockstep()
            else:
                self._run_paced()
        finally:
            wall = time.monotonic() - wall0
            self._log_summary(wall)
            self.close()

    def _done(self) -> bool:
        return self.duration_us is not None and self.vehicle.t_us >= self.duration_us

    def _run_paced(self) -> None:
        v = self.vehicle
        period_us = v.control_period_us
        wall0 = time.monotonic()
        sim0 = v.t_us
        next_stats = wall0 + self.stats_interval_s
        warned = False
        ack_delay_s = 0.0
        if self.speed > 0.0 and v.personality.value == "px4":
            # real PX4 acknowledges a command about 4 ms after it came, in wall time (sitl.px4_rules)
            ack_delay_s = px4_rules.COMMAND_ACK_DELAY_S / self.speed
            self._hold_acks = True
            for link in self.links:
                link.endpoint.hold_acks = True
        release_at: dict = {}                     # link -> wall time its held ACKs go out
        self._pace = [wall0, sim0]
        while not self._stop.is_set() and not self._done():
            if self.speed > 0.0:
                deadline = wall0 + (v.t_us + period_us - sim0) * 1e-6 / self.speed
                while not self._stop.is_set():
                    now = time.monotonic()
                    if ack_delay_s:
                        self._release_acks(release_at, now, ack_delay_s)
                    timeout = min([deadline, *release_at.values()]) - now
                    if deadline - now <= 0.0:
                        break
                    self._poll_io(min(max(timeout, 0.0), 0.1))
                late = time.monotonic() - deadline
                if late > 0.25:
                    wall0 += late
                    self._pace[0] = wall0
                    if not warned:
                        logger.warning("falling behind real time x%g by %.2f s; re-basing the schedule",
                                       self.speed, late)
                        warned = True
            else:
                self._poll_io(0.0)
            if self._stop.is_set():
                break
            self._deliver_due()
            v.step_period()
            self._after_step()
            if self.stats_interval_s > 0.0:
                now = time.monotonic()
                if now >= next_stats:
                    next_stats = now + self.stats_interval_s
                    self._log_stats(now - wall0)

    def _release_acks(self, release_at: dict, now: float, delay_s: float) -> None:
        """Send the held COMMAND_ACKs of each link whose delay has passed; start the delay of newly held ones."""
        due = False
        for link in self.links:
            ep = link.endpoint
            if not ep.holds:
                release_at.pop(link, None)
            elif link not in release_at:
                release_at[link] = now + delay_s
            elif now >= release_at[link]:
                ep.release_held()
                del release_at[link]
                due = True
        if due:
            self._flush()

    def start_in_process(self) -> "SitlServer":
        """Open (no thread, no loop) and send the telemetry of t = 0: the way to serve memory links in
        lockstep, where the client's setpoints then drive the simulation. Returns self."""
        if not self.lockstep:
            raise ServerError("an in-process SITL runs in lockstep only (nothing else would advance its time)")
        self.open()
        self._log_start()
        self._after_step()
        return self

    def memory_input(self, name: str, data: bytes) -> None:
        """A datagram from the in-process client of memory link ``name`` (processed as a UDP datagram)."""
        self._on_input(self._memory_link(name), bytes(data), None)

    def memory_output(self, name: str) -> list[bytes]:
        """The datagrams sent on memory link ``name`` since the last call, oldest first."""
        link = self._memory_link(name)
        out, link.outbox = link.outbox, []
        return out

    def _memory_link(self, name: str) -> _Link:
        for link in self.links:
            if link.kind == "memory" and link.name == name:
                return link
        raise ServerError(f"no memory link named {name!r}")

    def _run_lockstep(self) -> None:
        while not self._stop.is_set() and not self._done():
            self._poll_io(0.1)

    def _after_step(self) -> None:
        """Events, state-change log, telemetry and (lockstep) the period marker, then send."""
        v = self.vehicle
        self._steps += 1
        self._drain_events()
        ap = v.autopilot
        state = (ap.mode.name, ap.armed, ap.failsafe)
        if state != self._last_state:
            if self._last_state is not None:
                logger.info("t=%.3f s: mode %s, %s%s", v.t_s, state[0], "armed" if state[1] else "disarmed",
                            ", FAILSAFE" if state[2] else "")
            self._last_state = state
        t = v.t_us
        for link in self.links:
            link.endpoint.poll(t)
            if self.lockstep:
                link.endpoint.lockstep_marker(t)
        self._flush()

    def _drain_events(self) -> None:
        for ev in self.vehicle.pop_events():
            level = logging.WARNING if ev.severity <= 4 else logging.INFO
            logger.log(level, "t=%.3f s: %s", ev.t_us * 1e-6, ev.text)
            for link in self.links:
                link.endpoint.statustext(ev)

    # ------------------------------------------------------------------------------------------ input
    def _poll_io(self, timeout: float) -> None:
        for key, mask in self._sel.select(timeout):
            link = key.data
            if link is None:
                self._accept()
            elif link.kind == "udp":
                self._read_udp(link)
            elif link.kind == "serial":
                self._serial_io(link, mask)
            else:
                self._read_tcp(link)

    def _serial_io(self, link: _Link, mask: int) -> None:
        port = link.sock
        if mask & selectors.EVENT_WRITE:
            port.flush_pending()
            self._serial_interest(link)
        if mask & selectors.EVENT_READ:
            try:
                data = port.read()
            except Exception as exc:     # pyserial: the other end went away (EIO, "no data")
                logger.info("serial link %s: %s; closing", link.name, exc)
                self._drop_link(link)
                return
            if data:
                self._on_input(link, data, None)

    def _serial_interest(self, link: _Link) -> None:
        """Watch a serial port for writability only while it has bytes pending (see sitl.serialport)."""
        if link in self.links:
            events = selectors.EVENT_READ | (selectors.EVENT_WRITE if link.sock.pending else 0)
            if self._sel.get_key(link.sock).events != events:
                self._sel.modify(link.sock, events, link)

    def _read_udp(self, link: _Link) -> None:
        for _ in range(_MAX_READS_PER_WAKE):
            try:
                data, addr = link.sock.recvfrom(65535)
            except BlockingIOError:
                return
            except ConnectionRefusedError:  # ICMP port unreachable from an earlier send: nobody listens there
                link.recv_errors += 1
                continue
            self._on_input(link, data, addr)
            if self._stop.is_set():
                return

    def _accept(self) -> None:
        try:
            sock, addr = self._tcp_listener.accept()
        except BlockingIOError:
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._tcp_count += 1
        ep = VehicleEndpoint(self.vehicle, getattr(self.cfg.sitl.streams, self.cfg.sitl.tcp.streams),
                             name=f"tcp{self._tcp_count}", signing_key=self.signing_key,
                             signing_timestamp=signing_timestamp_now() if self.signing_key is not None else None,
                             signing_link_id=min(100 + self._tcp_count, 255))
        ep.hold_acks = self._hold_acks
        link = _Link(ep.name, "tcp", sock, addr, ep)
        self.links.append(link)
        self._sel.register(sock, selectors.EVENT_READ, link)
        logger.info("TCP client %s:%d connected (link %s)", addr[0], addr[1], link.name)

    def _read_tcp(self, link: _Link) -> None:
        try:
            data = link.sock.recv(65536)
        except BlockingIOError:
            return
        except OSError as exc:
            logger.info("TCP link %s: %s; closing", link.name, exc)
            self._drop_link(link)
            return
        if not data:
            logger.info("TCP link %s closed by the peer", link.name)
            self._drop_link(link)
            return
        self._on_input(link, data, link.remote)

    def _drop_link(self, link: _Link) -> None:
        self._unregister(link.sock)
        link.sock.close()
        self.links.remove(link)

    def _on_input(self, link: _Link, data: bytes, addr) -> None:
        t = self.vehicle.t_us
        if self.faults.active:
            at = self.faults.uplink(t)
            if at is None:
                return
            if at > t:
                self._qseq += 1
                heapq.heappush(self._up_q, (at, self._qseq, link, data, addr))
                return
        self._deliver(link, data, addr)

    def _deliver(self, link: _Link, data: bytes, addr) -> None:
        if link not in self.links:  # a TCP link closed while its data waited in the latency queue
            return
        ep = link.endpoint
        msgs = ep.parse(data, stream=link.kind in _STREAM_KINDS)
        if msgs and link.kind == "udp" and addr != link.remote:
            logger.info("link %s: peer is now %s:%d (was %s:%d)", link.name, addr[0], addr[1], *link.remote)
            link.remote = addr
        v = self.vehicle
        for msg in msgs:
            if self._pace is not None and msg.get_msgId() == _MSG_TIMESYNC:
                ep.handle(msg, self._paced_now_us())    # (a TIMESYNC answer tells the time within the period)
                continue
            ep.handle(msg, v.t_us)
            if self.lockstep and msg.get_msgId() in SETPOINT_MSG_IDS:
                self._drain_events()
                self._flush()
                v.step_period()
                self._after_step()
        # lockstep: once a setpoint has advanced time, replies wait for the next period (module docstring)
        if not (self.lockstep and v.t_us > 0) or any(msg.get_msgId() == _MSG_TIMESYNC for msg in msgs):
            self._drain_events()
            self._flush()

    def _paced_now_us(self) -> int:
        """Paced, the simulation time now [us]: the current period's start plus the wall time since, at the
        schedule's speed, short of the next period (the telemetry and commands keep the period's time)."""
        v = self.vehicle
        wall0, sim0 = self._pace
        now = sim0 + int((time.monotonic() - wall0) * self.speed * 1e6)
        return min(max(now, v.t_us), v.t_us + v.control_period_us - 1)

    def _deliver_due(self) -> None:
        t = self.vehicle.t_us
        q = self._up_q
        while q and q[0][0] <= t:
            _, _, link, data, addr = heapq.heappop(q)
            self._deliver(link, data, addr)
        q = self._down_q
        while q and q[0][0] <= t:
            _, _, link, data = heapq.heappop(q)
            self._transmit(link, data)

    # ------------------------------------------------------------------------------------------ output
    def _flush(self) -> None:
        t = self.vehicle.t_us
        faults = self.faults
        for link in list(self.links):
            for dgram in link.endpoint.data_to_send():
                if faults.active:
                    at = faults.downlink(t)
                    if at is None:
                        continue
                    if at > t:
                        self._qseq += 1
                        heapq.heappush(self._down_q, (at, self._qseq, link, dgram))
                        continue
                self._transmit(link, dgram)

    def _transmit(self, link: _Link, dgram: bytes) -> None:
        if link.kind == "memory":
            link.outbox.append(dgram)
            return
        if link.kind == "udp":
            try:
                link.sock.sendto(dgram, link.remote)
            except OSError as exc:  # e.g. ICMP unreachable, or no route: count it, the link stays up
                link.send_errors += 1
                if link.send_errors == 1:
                    logger.info("link %s: send to %s:%d failed (%s); counting further failures", link.name,
                                link.remote[0], link.remote[1], exc)
            return
        if link not in self.links:
            return
        if link.kind == "serial":
            link.sock.write(dgram)
            if link.sock.pending:
                self._serial_interest(link)
            return
        link.pending += dgram
        if len(link.pending) > _TCP_PENDING_LIMIT:
            link.send_errors += 1
            del link.pending[:len(link.pending) - _TCP_PENDING_LIMIT]
        try:
            sent = link.sock.send(link.pending)
        except BlockingIOError:
            return
        except OSError as exc:
            logger.info("TCP link %s: %s; closing", link.name, exc)
            self._drop_link(link)
            return
        del link.pending[:sent]

    # ------------------------------------------------------------------------------------------ reports
    def stats(self) -> dict:
        """Counters: per link (endpoint counters plus transport errors), link faults, simulation time."""
        out = {"t_s": self.vehicle.t_s if self.vehicle else 0.0, "links": {}}
        for link in list(self.links):
            d = link.endpoint.counters.as_dict()
            d["send_errors"] = link.send_errors
            d["recv_errors"] = link.recv_errors
            if link.kind == "serial":
                d["serial_dropped_bytes"] = link.sock.dropped_bytes
            out["links"][link.name] = d
        if self.faults is not None:
            out["faults"] = {"lost_uplink": self.faults.lost_uplink, "lost_downlink": self.faults.lost_downlink,
                             "blackout_drops": self.faults.blackout_drops}
        return out

    def _log_start(self) -> None:
        v = self.vehicle
        pacing = "lockstep" if self.lockstep else ("as fast as possible" if self.speed == 0 else f"x{self.speed:g}")
        logger.info("SITL %s, system %d, seed %d, physics %g Hz, control %g Hz, pacing %s%s",
                    v.personality.value, v.sitl.system_id, v.seed, v.physics_rate_hz,
                    1e6 / v.control_period_us, pacing, ", signing on" if self.signing_key else "")
        for link in self.links:
            if link.kind == "udp":
                logger.info("UDP link %s: local %s:%d -> %s:%d", link.name, *link.sock.getsockname(), *link.remote)
            elif link.kind == "serial":
                logger.info("serial link %s at %d baud (%s profile)", link.remote, link.sock.baud,
                            next(s.streams for s in self.serial_specs if s.path == link.remote))
        if self._tcp_listener is not None:
            logger.info("TCP server on %s:%d", *self._tcp_listener.getsockname())

    def _log_stats(self, wall_s: float) -> None:
        v = self.vehicle
        parts = []
        for link in self.links:
            c = link.endpoint.counters
            parts.append(f"{link.name}: in {c.frames_in} out {c.messages_out} dropped {c.dropped_frames()} "
                         f"garbage {c.garbage_bytes} B")
        logger.info("t=%.1f s (x%.1f): %s", v.t_s, v.t_s / wall_s if wall_s > 0 else 0.0, "; ".join(parts))

    def _log_summary(self, wall_s: float) -> None:
        v = self.vehicle
        if v is None:
            return
        logger.info("stopped at t=%.3f s after %.3f s wall (x%.1f)", v.t_s, wall_s, v.t_s / wall_s if wall_s else 0.0)
        for link in self.links:
            nonzero = {k: n for k, n in link.endpoint.counters.as_dict().items() if n}
            logger.info("link %s: %s, send errors %d%s", link.name, nonzero, link.send_errors,
                        f", unsupported message ids {dict(link.endpoint.unsupported_ids)}"
                        if link.endpoint.unsupported_ids else "")
