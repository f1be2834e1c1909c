"""The results table of a campaign: one row per run, in one Parquet file (pyarrow), read back with pandas.

Rows are kept in memory as they come and the whole table is rewritten (to a temporary file, then renamed
over the table) at most every ``flush_every_s`` and when the campaign ends or is interrupted, so the file on
disk is always a complete table of finished runs: an interrupted campaign loses no finished run that was
flushed, and Ctrl-C flushes before it exits. A rerun reads the keys already in the table and skips those runs.
"""

from __future__ import annotations

import os
from pathlib import Path

from flightctl.io.clock import monotonic

__all__ = ["ResultsTable", "read_table"]


def read_table(path: str | Path):
    """The results table at ``path`` as a pandas DataFrame (an empty one if there is no file)."""
    import pandas as pd

    path = Path(path)
    if not path.exists():
        return pd.DataFrame()
    return pd.read_parquet(path, engine="pyarrow")


class ResultsTable:
    """A campaign's results table at ``path`` (its rows so far, and the new ones until written)."""

    def __init__(self, path: str | Path, flush_every_s: float = 5.0, clock=monotonic):
        self.path = Path(path)
        self.flush_every_s = flush_every_s
        self._clock = clock
        self._old = read_table(self.path)
        self._new: list[dict] = []
        self._last_flush = clock()
        self.written = 0

    def keys(self) -> set[str]:
        """The keys of the runs in the table (on disk and not yet written)."""
        keys = set(self._old["key"]) if "key" in self._old.columns else set()
        return keys | {r["key"] for r in self._new}

    def add(self, rows: list[dict]) -> None:
        """Add finished runs; write the table if the last write is ``flush_every_s`` old."""
        self._new.extend(rows)
        if self._clock() - self._last_flush >= self.flush_every_s:
            self.flush()

    def frame(self):
        """Every row (old and new) as one DataFrame."""
        import pandas as pd

        if not self._new:
            return self._old
        new = pd.DataFrame(self._new)
        if self._old.empty:
            return new
        return pd.concat([self._old, new], ignore_index=True)

    def flush(self) -> None:
        """Write the whole table (temporary file, then an atomic rename)."""
        self._last_flush = self._clock()
        if not self._new:
            return
        df = self.frame()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        df.to_parquet(tmp, engine="pyarrow", index=False)
        os.replace(tmp, self.path)
        self.written += len(self._new)
        self._old, self._new = df, []
