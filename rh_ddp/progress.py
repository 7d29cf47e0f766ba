"""What long work is doing, live on a terminal: the phase, the iteration against the cap, the worst cost, α, the
time left; one clean final line per phase.

A :class:`ProgressDisplay` draws one `tqdm <https://tqdm.github.io>`_ line at a time on a stream (stderr) for the
phase that runs (HS-DDP, RH-DDP, the per-vertex bound, the grid evaluation, the animation, a batch's tasks) and,
when the phase ends, replaces it by one final line ("RH-DDP: 42/200 iterations, worst cost 12.34, α 1e+03, 3.1 s").
tqdm rather than rich: one line that redraws itself is all this needs, and tqdm does exactly that, on any stream,
without a console object between the program and stderr.

The code that does the work does not hold a display: it opens its phases with :func:`phase`, a context manager that
yields a :class:`Phase` — a solver callback (:class:`~rh_ddp.solver.IterationInfo` in, as ``callback=`` of
:func:`rh_ddp.solve` takes it) that also counts items (:meth:`Phase.advance`). The phases go to the display that
:func:`showing` made current (a context variable) and, without one, to nothing at all: a library call, a test, a
batch's worker shows nothing. The command line makes one with :func:`for_command`: only when stderr is a terminal,
and not with ``--json``, ``--quiet`` or ``--verbose`` (which keeps the per-iteration log,
:class:`~rh_ddp.solver.VerboseLog`, instead). The display writes to stderr only, so stdout stays the report.
"""

from __future__ import annotations

import contextlib
import contextvars
import math
import sys
import time
from typing import Iterator

#: The display the phases opened now go to (None: no display, phases are silent).
_CURRENT: contextvars.ContextVar["ProgressDisplay | None"] = contextvars.ContextVar("rh_ddp_progress", default=None)


def _is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):  # no isatty, or a closed stream
        return False


def for_command(stream=None, *, json: bool = False, quiet: bool = False, verbose: bool = False
                ) -> "ProgressDisplay | None":
    """The display a command shows its long work on: on ``stream`` (stderr by default) if it is a terminal and
    none of ``json``, ``quiet``, ``verbose`` asks otherwise; None (nothing shown) else."""
    stream = sys.stderr if stream is None else stream
    if json or quiet or verbose or stream is None or not _is_terminal(stream):
        return None
    return ProgressDisplay(stream)


@contextlib.contextmanager
def showing(display: "ProgressDisplay | None") -> Iterator["ProgressDisplay | None"]:
    """Send the phases opened inside the block to ``display`` (None: to nothing)."""
    token = _CURRENT.set(display)
    try:
        yield display
    finally:
        _CURRENT.reset(token)


def phase(name: str, *, cap: int | None = None, total: int | None = None, unit: str = "",
          alpha: bool = False) -> contextlib.AbstractContextManager["Phase"]:
    """A phase of long work on the current display (:func:`showing`), or a silent one without a display.

    ``cap``: an iterative solve's iteration cap (the phase is then a solver callback, and its time left is the time
    to the cap, an upper bound); ``total``: the number of items the phase counts with :meth:`Phase.advance`,
    ``unit`` their name ("vertices"); neither: only the time it takes. ``alpha``: show the solver's α (RH-DDP's
    log-sum-exp tightness; an HS-DDP's α means nothing)."""
    display = _CURRENT.get()
    if display is None:
        return contextlib.nullcontext(SILENT)
    return display.phase(name, cap=cap, total=total, unit=unit, alpha=alpha)


class Phase:
    """One phase's line: a solver callback (``phase(info)`` after every iteration) and a counter
    (:meth:`advance`). Without a bar (:data:`SILENT`) both do nothing."""

    def __init__(self, name: str, bar=None, cap: int | None = None, total: int | None = None, unit: str = "",
                 alpha: bool = False):
        self.name, self.cap, self.total, self.unit, self.show_alpha = name, cap, total, unit, alpha
        self._bar = bar
        self.done = 0              # iterations (with a cap) or items counted
        self.worst_cost = math.nan  # the last iteration's worst cost, or the value given to advance
        self.alpha = math.nan
        self.note = ""

    def __call__(self, info) -> None:
        """After each solver iteration (an :class:`~rh_ddp.solver.IterationInfo`)."""
        if self._bar is None:
            return
        self.done = info.iteration + 1  # counted over every inner solve of an augmented-Lagrangian loop
        self.worst_cost = info.worst_cost
        self.alpha = info.alpha
        self._redraw(self.done)

    def advance(self, count: int = 1, worst_cost: float | None = None, note: str = "") -> None:
        """``count`` more items done; ``worst_cost``: an item's cost (the phase shows the largest so far);
        ``note``: a few words about the last item."""
        if self._bar is None:
            return
        self.done += count
        if worst_cost is not None:
            self.worst_cost = worst_cost if math.isnan(self.worst_cost) else max(self.worst_cost, worst_cost)
        self.note = note
        self._redraw(self.done)

    def _fields(self) -> list[str]:
        out = []
        if math.isfinite(self.worst_cost):
            out.append(f"worst cost {self.worst_cost:.6g}")
        elif self.done and not math.isnan(self.worst_cost):
            out.append("worst cost inf")
        if self.show_alpha and math.isfinite(self.alpha):
            out.append(f"α {self.alpha:.3g}")
        if self.note:
            out.append(self.note)
        return out

    def _redraw(self, n: int) -> None:
        bar = self._bar
        bar.set_postfix_str(", ".join(self._fields()), refresh=False)
        bar.update(min(n, bar.total) - bar.n if bar.total else n - bar.n)

    def final_line(self, seconds: float) -> str:
        """The line that stays when the phase ends."""
        parts = []
        if self.cap is not None:
            parts.append(f"{self.done}/{self.cap} iterations")
        elif self.total is not None:
            parts.append(f"{self.done}/{self.total} {self.unit}".rstrip())
        parts += self._fields()
        parts.append(f"{seconds:.1f} s")
        return f"{self.name}: " + ", ".join(parts)


#: The phase of no display: its callback and counter do nothing.
SILENT = Phase("")


class ProgressDisplay:
    """Phases, one at a time, drawn on a terminal stream by tqdm; each ends as one final line."""

    #: seconds between two redraws of a line (tqdm's mininterval): a solver's iterations can be much faster
    REDRAW_INTERVAL = 0.1

    def __init__(self, stream):
        self.stream = stream

    @contextlib.contextmanager
    def phase(self, name: str, *, cap: int | None = None, total: int | None = None, unit: str = "",
              alpha: bool = False) -> Iterator[Phase]:
        from tqdm import tqdm

        if cap is not None:
            count = f"{{n_fmt}}/{{total_fmt}} iterations{{postfix}} [{{elapsed}}, ≤{{remaining}} to the cap]"
        elif total is not None:
            count = f"{{n_fmt}}/{{total_fmt}} {unit}{{postfix}} [{{elapsed}}, {{remaining}} left]"
        else:
            count = "{elapsed}"
        tqdm.monitor_interval = 0  # no monitor thread: a batch forks worker processes
        bar = tqdm(total=cap if cap is not None else total, file=self.stream, desc=name, leave=False,
                   mininterval=self.REDRAW_INTERVAL, dynamic_ncols=True, bar_format="{desc}: " + count)
        shown = Phase(name, bar, cap=cap, total=total, unit=unit, alpha=alpha)
        t0 = time.perf_counter()
        try:
            yield shown
        except BaseException:
            bar.close()  # (the error or the interruption says what happened)
            raise
        bar.close()
        self.stream.write(shown.final_line(time.perf_counter() - t0) + "\n")
        self.stream.flush()
