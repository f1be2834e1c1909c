"""I/O at the edge: .tlog writing (:mod:`flightctl.io.tlog`); sockets and the wall clock live only here."""

from flightctl.io.tlog import MAX_RECORD_BYTES, TlogWriter, iter_tlog_records, rotated_path

__all__ = ["MAX_RECORD_BYTES", "TlogWriter", "iter_tlog_records", "rotated_path"]
