"""Progress of long work (the study, figure writing, a long replay) and the notice before numba's first compile.

On a terminal a tqdm progress bar (on stderr); otherwise (a pipe, a CI log) plain lines ``desc: k/n unit``,
which a log keeps readable where a bar's carriage returns would not. tqdm is used rather than rich because
it is small, has no dependencies of its own, and draws a bar on any terminal; rich's tables and colours are
not needed here.
"""

from __future__ import annotations

import sys
import threading
from contextlib import contextmanager
from typing import Callable, TextIO

from flightctl.io.clock import monotonic


class Progress:
    """Progress of ``total`` steps: a tqdm bar on a terminal, plain lines otherwise.

    Parameters
    ----------
    total : number of steps.
    desc : what is being done ('study', 'figures').
    unit : name of one step ('config', 'figure', '%').
    stream : where to write (default stderr); a bar only if it is a terminal (``isatty()``).
    delay_s : show nothing until this long [s] after the start (short work stays silent).
    min_interval_s : plain lines at most this often [s] (the last step is always written).
    quiet : write nothing at all.
    """

    def __init__(self, total: int, desc: str, unit: str = "", stream: TextIO | None = None, delay_s: float = 0.0,
                 min_interval_s: float = 0.0, quiet: bool = False) -> None:
        self.total, self.desc, self.unit = int(total), desc, unit
        self.stream = sys.stderr if stream is None else stream
        self.delay_s, self.min_interval_s, self.quiet = delay_s, min_interval_s, quiet
        self.n = 0
        self._t0 = monotonic()
        self._last_line = -1e9
        self._bar = None
        isatty = getattr(self.stream, "isatty", None)
        if not quiet and isatty is not None and isatty():
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, desc=desc, unit=f" {unit}" if unit else "it", file=self.stream,
                             delay=delay_s, leave=True, dynamic_ncols=True)

    def update(self, n: int = 1, note: str = "") -> None:
        """``n`` more steps done; ``note`` says which (the plain line shows it)."""
        self.set(self.n + n, note)

    def set(self, n: int, note: str = "") -> None:
        """``n`` steps done in all."""
        n = min(int(n), self.total)
        if n == self.n and note == "":
            return
        step = n - self.n
        self.n = n
        if self.quiet:
            return
        if self._bar is not None:
            if note:
                self._bar.set_postfix_str(note, refresh=False)
            self._bar.update(step)
            return
        now = monotonic()
        if now - self._t0 < self.delay_s and n < self.total:
            return
        if n < self.total and now - self._last_line < self.min_interval_s:
            return
        if now - self._t0 < self.delay_s:        # finished before the delay: stay silent
            return
        self._last_line = now
        unit = f" {self.unit}" if self.unit else ""
        self.stream.write(f"{self.desc}: {n}/{self.total}{unit}" + (f" ({note})" if note else "")
                          + f" [{now - self._t0:.0f} s]\n")
        self.stream.flush()

    def close(self) -> None:
        """End the bar (a no-op for plain lines)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Poller:
    """Call ``fn`` every ``interval_s`` [s] from a background thread until :meth:`stop` (a replay's progress:
    the replay itself runs on; ``fn`` only reads counters)."""

    def __init__(self, fn: Callable[[], None], interval_s: float = 0.5) -> None:
        self._fn, self._interval = fn, interval_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="progress", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self._interval):
            self._fn()

    def stop(self) -> None:
        """Stop polling and wait for the thread."""
        self._stop.set()
        self._thread.join(timeout=2.0)


# ------------------------------------------------------------------------------------------ numba's compile
#: what the first run after an install costs, measured on a 2-core machine (numba's cache cleared, ``flightctl``
#: against the bundled SITL: 39 s wall, 21 s of CPU time at a load of 2.5, the next run 4.5 s; 250 s wall at a
#: load of 15)
FIRST_COMPILE_S = "about 40 s"

NOTICE = (f"compiling flightctl's numerical kernels with numba: the first run after an install or an update does "
          f"this once ({FIRST_COMPILE_S} on 2 idle cores, longer on a busy machine); they are cached on disk, so "
          f"later runs start in a few seconds")


@contextmanager
def compile_notice(log: Callable[[str], None]):
    """While the ``with`` block runs, say in one line (``log(NOTICE)``), just before numba starts its first
    compile, what is happening and about how long it takes; nothing when every kernel comes from numba's
    on-disk cache (``cache=True`` keeps it in the ``__pycache__`` beside each source file, or under
    ``$NUMBA_CACHE_DIR``). numba announces a compile (its ``numba:compile`` event) only on a cache miss, so
    the line appears exactly when a compile starts, in whichever thread compiles."""
    try:
        from numba.core import event
    except ImportError:           # numba missing: the kernels run as Python, nothing compiles
        yield
        return
    lock = threading.Lock()
    said = []

    class _Notice(event.Listener):
        def on_start(self, ev) -> None:
            with lock:
                if said:
                    return
                said.append(True)
            log(NOTICE)

        def on_end(self, ev) -> None:
            pass

    listener = _Notice()
    event.register("numba:compile", listener)
    try:
        yield
    finally:
        event.unregister("numba:compile", listener)
