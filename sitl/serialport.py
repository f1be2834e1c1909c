"""The serial edge of the SITL: a UART (or one end of a pty pair) as a non-blocking MAVLink byte stream.

A companion computer talks to a flight controller over a UART (a Raspberry Pi on a Pixhawk's TELEM2 at
921600 baud). ``python -m sitl --serial PATH[,BAUD]`` serves the vehicle on such a port; for tests and for a
companion on the same machine, one end of a pty pair made by socat stands in for the cable::

    socat -d -d pty,raw,echo=0,link=/tmp/ap pty,raw,echo=0,link=/tmp/companion &
    python -m sitl --serial /tmp/ap,921600 &
    flightctl --connect /tmp/companion,921600

The port is opened with pyserial, raw, 8N1, no flow control, reads and writes never wait. Bytes that the
port cannot take at once (the peer is not reading) are kept, up to :data:`PENDING_LIMIT`, and written when it
is writable again (the server watches for that); past the limit the oldest are dropped and counted. A pty has
no baud rate: bytes pass as fast as both ends read them, where a real UART carries about BAUD/10 bytes/s.
"""

from __future__ import annotations

__all__ = ["SerialPort", "SerialPortError", "parse_serial_spec", "PENDING_LIMIT", "DEFAULT_BAUD"]

DEFAULT_BAUD = 921600
#: bytes kept for a port that is not writable (about 1 s of telemetry of the onboard profile)
PENDING_LIMIT = 1 << 16


class SerialPortError(RuntimeError):
    """The port cannot be opened (no such device, permissions, not a tty, no pyserial)."""


def parse_serial_spec(text: str) -> tuple[str, int]:
    """``PATH[,BAUD]`` -> (path, baud); BAUD defaults to :data:`DEFAULT_BAUD` (ValueError if malformed)."""
    path, _, baud = text.partition(",")
    path = path.strip()
    if not path:
        raise ValueError(f"expected PATH[,BAUD], got {text!r}")
    if not baud.strip():
        return path, DEFAULT_BAUD
    if not baud.strip().isdigit() or int(baud) <= 0:
        raise ValueError(f"expected PATH[,BAUD] with an integer BAUD > 0, got {text!r}")
    return path, int(baud)


class SerialPort:
    """One serial device, non-blocking (module docstring).

    Parameters
    ----------
    path : str
        Device, e.g. ``/dev/ttyAMA0`` or a pty's link.
    baud : int
        Line speed [bit/s] (ignored by a pty).

    Attributes
    ----------
    pending : bytearray
        Bytes not yet written.
    dropped_bytes : int
        Bytes dropped because :attr:`pending` was full.
    """

    def __init__(self, path: str, baud: int = DEFAULT_BAUD) -> None:
        try:
            import serial
        except ImportError as exc:  # pragma: no cover - pyserial is a dependency
            raise SerialPortError(f"serial {path}: pyserial is not installed ({exc})") from None
        try:
            self._port = serial.Serial(path, int(baud), timeout=0, write_timeout=0, rtscts=False, dsrdtr=False,
                                       xonxoff=False)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise SerialPortError(f"cannot open serial {path} at {baud} baud: {exc}") from None
        self.path, self.baud = path, int(baud)
        self.pending = bytearray()
        self.dropped_bytes = 0
        self._closed = False

    def fileno(self) -> int:
        """The port's file descriptor (-1 once closed), for selectors."""
        return -1 if self._closed else self._port.fileno()

    def read(self) -> bytes:
        """The bytes waiting (b'' when none)."""
        n = self._port.in_waiting
        return bytes(self._port.read(n)) if n else b""

    def write(self, data: bytes) -> None:
        """Write ``data`` after whatever is pending, as much as the port takes now; keep the rest."""
        self.pending += data
        self.flush_pending()

    def flush_pending(self) -> None:
        """Write as much of :attr:`pending` as the port takes now; drop the oldest past PENDING_LIMIT."""
        if self.pending:
            try:
                n = self._port.write(self.pending) or 0
            except Exception:      # pyserial's write timeout (nothing taken) or a full buffer
                n = 0
            del self.pending[:n]
        if len(self.pending) > PENDING_LIMIT:
            excess = len(self.pending) - PENDING_LIMIT
            self.dropped_bytes += excess
            del self.pending[:excess]

    def close(self) -> None:
        """Close the port (idempotent)."""
        if not self._closed:
            self._closed = True
            self._port.close()
