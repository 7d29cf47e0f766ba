"""Wall-clock timing by medians of repeated runs, peers interleaved so that a busy machine slows both alike."""

from __future__ import annotations

import gc
import statistics
import time
from typing import Callable, NamedTuple


class Timed(NamedTuple):
    """What a function returns that times itself (another process's solve: the pipe to it is not timed)."""

    seconds: float
    output: object


#: The clocks a benchmark can time with: the wall clock, or the CPU time of the process (all its threads), which
#: on a shared machine leaves out the time other processes hold the cores (a run longer than the scheduler's slice
#: is preempted more often than a shorter one, so under load the wall clock inflates the longer peer's time more).
CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}


def time_once(fn: Callable[[], object], clock: Callable[[], float] = time.perf_counter) -> tuple[float, object]:
    """(seconds, output) of one call: ``clock`` around it, or the function's own time if it returns a
    :class:`Timed`."""
    t = clock()
    out = fn()
    dt = clock() - t
    return (out.seconds, out.output) if isinstance(out, Timed) else (dt, out)


#: How the rounds of :func:`interleaved_medians` collect their garbage. The collector is off inside every sample and
#: runs between rounds. "frozen" (the default): the objects alive after the warm-up rounds (every imported library's:
#: numba's, llvmlite's, Crocoddyl's and Pinocchio's bindings...) are moved out of the collector's reach
#: (``gc.freeze``), so the collection between rounds goes through what the rounds allocated; the samples are solves
#: in steady state, as a control loop calls them. "full": each collection goes through the whole heap, which evicts
#: the caches, so that every sample starts cold (measured on the double integrator, 2026-12-25: HS-DDP 0.35 -> 0.74
#: ms, Crocoddyl 1.02 -> 1.37 ms: a solve that runs Python between its kernels loses more than one in C++).
COLLECTIONS = ("frozen", "full")


def interleaved_medians(fns: dict[str, Callable[[], object]], repeats: int, warmup: int = 1,
                        clock: Callable[[], float] = time.perf_counter, collection: str = "frozen"
                        ) -> tuple[dict[str, dict], dict[str, object]]:
    """Run every function ``repeats`` times, round-robin, after ``warmup`` untimed rounds, the garbage collected
    between rounds as ``collection`` says (:data:`COLLECTIONS`).

    Returns ({name: {"median_s", "min_s", "max_s", "repeats", "samples_s"}}, {name: last output}).
    """
    if collection not in COLLECTIONS:
        raise ValueError(f"collection must be one of {', '.join(COLLECTIONS)}, got {collection!r}.")
    outs = {}
    for _ in range(warmup):
        for name, fn in fns.items():
            outs[name] = time_once(fn)[1]
    samples = {name: [] for name in fns}
    gc_was_enabled = gc.isenabled()
    gc.disable()  # no collector pauses inside a sample (both peers allocate little)
    gc.collect()
    if collection == "frozen":
        gc.freeze()
    try:
        for _ in range(repeats):
            for name, fn in fns.items():
                dt, outs[name] = time_once(fn, clock)
                samples[name].append(dt)
            gc.collect()
    finally:
        if collection == "frozen":
            gc.unfreeze()
        if gc_was_enabled:
            gc.enable()
    stats = {name: {"median_s": statistics.median(s), "min_s": min(s), "max_s": max(s), "repeats": len(s),
                    "samples_s": s}
             for name, s in samples.items()}
    return stats, outs


def paired_ratio_median(stats: dict, num: str, den: str) -> float:
    """Median over rounds of num/den timed in the same round (less sensitive to a busy machine than the ratio of
    medians: both members of a pair see the same load)."""
    return statistics.median(a / b for a, b in zip(stats[num]["samples_s"], stats[den]["samples_s"]))
