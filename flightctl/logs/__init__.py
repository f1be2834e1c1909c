"""Flight-log readers: PX4 ULog (.ulg, via pyulog) and ArduPilot DataFlash (.bin, via pymavlink's
DFReader) into the project's typed samples (:mod:`flightctl.types`, :mod:`flightctl.mavlink.events`).

Damaged files load as far as they can, with warnings naming byte offsets; :class:`LogFormatError`
only when nothing usable is found. MAVLink telemetry logs (.tlog) are detected here but read by
:mod:`flightctl.io.tlog`.
"""

from __future__ import annotations

from pathlib import Path

from flightctl.logs.common import LogData, LogFormatError, gc_paused
from flightctl.logs.detect import detect_format

__all__ = ["LogData", "LogFormatError", "detect_format", "read_log"]


def read_log(path, *, t_start_s: float | None = None, t_end_s: float | None = None) -> LogData:
    """Read a ULog or DataFlash flight log, whatever its file name, into a :class:`LogData`.

    Parameters
    ----------
    path : str or Path
        The log file; its format comes from its content (:func:`detect_format`).
    t_start_s, t_end_s : float, optional
        Keep samples with t_start_s <= t <= t_end_s [s, on the log's own clock (autopilot boot
        time), the clock of every ``t_us``]; None = from the start / to the end.

    Raises
    ------
    LogFormatError
        For a tlog (read those with :mod:`flightctl.io.tlog`), an empty, unreadable or unrecognised
        file, or a log with no usable sensor data. The message names the file.
    """
    with gc_paused():           # (tens of thousands of objects, no cycles: see gc_paused)
        return _read_log(Path(path), t_start_s, t_end_s)


def _read_log(p: Path, t_start_s, t_end_s) -> LogData:
    try:
        size = p.stat().st_size
    except OSError as e:
        raise LogFormatError(f"{p}: cannot read: {e}") from e
    if size == 0:
        raise LogFormatError(f"{p}: empty file (0 bytes)")
    fmt = detect_format(p)
    if fmt == "ulog":
        from flightctl.logs.ulog import read_ulog
        return read_ulog(p, t_start_s=t_start_s, t_end_s=t_end_s)
    if fmt == "dataflash":
        from flightctl.logs.dataflash import read_dataflash
        return read_dataflash(p, t_start_s=t_start_s, t_end_s=t_end_s)
    if fmt == "tlog":
        raise LogFormatError(f"{p}: a MAVLink telemetry log (tlog): read_log reads ULog and DataFlash only; "
                             f"use flightctl.io.tlog for tlogs")
    try:
        with open(p, "rb") as f:
            head = f.read(16)
    except OSError as e:
        raise LogFormatError(f"{p}: cannot read: {e}") from e
    raise LogFormatError(f"{p}: not a ULog, DataFlash or tlog file (unrecognised content; first bytes "
                         f"{head.hex(' ')}{' ...' if size > 16 else ''})")
