"""The MAVLink link at the I/O edge: connection strings, raw bytes in and out.

pymavlink's connections (``mavutil.mavlink_connection``) own the sockets and serial ports; parsing is
left to :class:`flightctl.mavlink.codec.Codec` so that garbage is counted, not raised. Accepted URLs:

* pymavlink strings: ``udpin:0.0.0.0:14540``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT``, ``tcpin:HOST:PORT``,
  serial as ``/dev/ttyACM0,921600`` (or ``/dev/ttyACM0`` at 57600 baud);
* MAVSDK-style URLs: ``udpin://HOST:PORT``, ``udpout://HOST:PORT``, ``tcp://HOST:PORT``,
  ``serial:///dev/ttyACM0:921600``; the deprecated ``udp://HOST:PORT`` means ``udpin``.

``udpin:HOST:0`` listens on a port the operating system picks when it binds (the bundled SITL's link, with
no window between choosing a free port and binding it); the open link's ``spec`` then names that port.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, replace


class LinkError(RuntimeError):
    """A link could not be opened or used (the message says which URL and why)."""


@dataclass(frozen=True)
class LinkSpec:
    """A parsed connection URL: the pymavlink device string and the baud rate (serial only)."""

    device: str
    baud: int
    kind: str   # 'udpin' | 'udpout' | 'tcp' | 'tcpin' | 'serial' | 'memory' (sitl.inprocess)


_MAVSDK = re.compile(r"^(udpin|udpout|udp|tcp|tcpin|serial)://(.+)$")


def parse_url(url: str) -> LinkSpec:
    """Normalise a pymavlink or MAVSDK-style connection URL (module docstring) to a LinkSpec."""
    url = url.strip()
    if not url:
        raise LinkError("empty connection URL")
    m = _MAVSDK.match(url)
    if m:
        scheme, rest = m.groups()
        if scheme == "serial":
            path, _, baud = rest.rpartition(":") if re.search(r":\d+$", rest) else (rest, "", "")
            return LinkSpec(path, int(baud) if baud else 57600, "serial")
        scheme = "udpin" if scheme == "udp" else scheme
        if scheme == "udpin" and rest.startswith(":"):
            rest = "0.0.0.0" + rest          # MAVSDK's udp://:14540 listens on every interface
        _host_port(rest, url, any_port=scheme == "udpin")
        return LinkSpec(f"{scheme}:{rest}", 0, scheme)
    for scheme in ("udpin", "udpout", "tcpin", "tcp"):
        if url.startswith(scheme + ":"):
            _host_port(url[len(scheme) + 1:], url, any_port=scheme == "udpin")
            return LinkSpec(url, 0, scheme)
    if url.startswith("udp:"):
        _host_port(url[4:], url, any_port=True)
        return LinkSpec("udpin:" + url[4:], 0, "udpin")
    if url.startswith("/") or url.upper().startswith("COM"):
        path, _, baud = url.partition(",")
        try:
            return LinkSpec(path, int(baud) if baud else 57600, "serial")
        except ValueError:
            raise LinkError(f"bad baud rate in {url!r}: expected '/dev/ttyX,BAUD' with an integer BAUD") from None
    raise LinkError(f"unrecognised connection URL {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, "
                    "tcp:HOST:PORT, /dev/ttyX,BAUD or udpin:// / udpout:// URLs")


def _host_port(text: str, url: str, any_port: bool = False) -> tuple[str, int]:
    """(host, port) of ``HOST:PORT``; port 0 (the OS picks one) only where ``any_port`` (a udpin listener)."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not (0 if any_port else 1) <= int(port) < 65536:
        raise LinkError(f"bad HOST:PORT in {url!r}")
    return host, int(port)


class Link:
    """Raw-bytes MAVLink link (the only place with sockets and serial ports).

    UDP is handled here directly: ``udpin`` binds and answers the peer it last heard *a valid frame
    from* (:meth:`accept_peer`, called by the owner once the codec has parsed something), so that
    garbage from another address cannot hijack the link; ``udpout`` sends to a fixed address. TCP and
    serial go through pymavlink's connections. ``recv()`` returns whatever bytes are waiting (b'' if
    none) without blocking; ``send(data)`` writes packed frames.
    """

    def __init__(self, url: str) -> None:
        self.spec = parse_url(url)
        self.sock = None
        self.conn = None
        self.peer = None
        self.last_from = None
        kind = self.spec.kind
        try:
            if kind in ("udpin", "udpout"):
                import socket

                host, port = _host_port(self.spec.device.split(":", 1)[1], url, any_port=kind == "udpin")
                self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
                if kind == "udpin":
                    self.sock.bind((host, port))
                    if port == 0:            # the port the OS picked, named in the spec
                        self.spec = replace(self.spec, device=f"udpin:{host}:{self.sock.getsockname()[1]}")
                else:
                    self.sock.bind(("", 0))
                    self.peer = (host, port)
                self.sock.setblocking(False)
                return
            from pymavlink import mavutil

            if kind == "serial":
                if not os.path.exists(self.spec.device):
                    raise LinkError(f"serial device {self.spec.device} does not exist")
                self.conn = mavutil.mavlink_connection(self.spec.device, baud=self.spec.baud, source_system=245)
            else:
                self.conn = mavutil.mavlink_connection(self.spec.device, source_system=245, source_component=191)
        except LinkError:
            raise
        except Exception as exc:  # OSError, socket.error, serial errors...
            if self.sock is not None:
                self.sock.close()
            raise LinkError(f"cannot open {url!r}: {exc}") from exc

    @property
    def local_port(self) -> int | None:
        """The UDP port this link's socket is bound to (udpin: the one it listens on), else None."""
        return self.sock.getsockname()[1] if self.sock is not None else None

    def fileno(self) -> int:
        """File descriptor for select(), or -1 when the connection has none."""
        if self.sock is not None:
            return self.sock.fileno()
        try:
            return self.conn.fd if self.conn.fd is not None else self.conn.port.fileno()
        except Exception:
            return -1

    def recv(self, max_bytes: int = 65535) -> bytes:
        """Bytes waiting on the link (b'' when none); remembers the sender in ``last_from``."""
        if self.sock is not None:
            try:
                data, self.last_from = self.sock.recvfrom(max_bytes)
            except (BlockingIOError, InterruptedError):
                return b""
            except ConnectionRefusedError:
                return b""
            except OSError as exc:
                raise LinkError(f"receive failed on {self.spec.device}: {exc}") from exc
            return data
        try:
            data = self.conn.recv(max_bytes)
        except (BlockingIOError, TimeoutError):
            return b""
        except OSError as exc:
            raise LinkError(f"receive failed on {self.spec.device}: {exc}") from exc
        return bytes(data) if data else b""

    def accept_peer(self) -> None:
        """The last datagram held a valid frame: answer its sender from now on (udpin)."""
        if self.sock is not None and self.spec.kind == "udpin" and self.last_from is not None:
            self.peer = self.last_from

    def send(self, data: bytes) -> None:
        """Write packed MAVLink bytes (dropped on a udpin link that has not heard a valid frame yet)."""
        if not data:
            return
        try:
            if self.sock is not None:
                if self.peer is not None:
                    self.sock.sendto(data, self.peer)
            else:
                self.conn.write(data)
        except (BlockingIOError, ConnectionRefusedError):
            pass          # a full buffer or an absent peer: a datagram lost, as UDP may
        except OSError as exc:
            raise LinkError(f"send failed on {self.spec.device}: {exc}") from exc

    def close(self) -> None:
        """Close the socket or connection."""
        if self.sock is not None:
            self.sock.close()
        if self.conn is not None:
            try:
                self.conn.close()
            except Exception:
                pass
