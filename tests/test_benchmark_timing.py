"""benchmarks/timing.py's interleaved rounds: the collector off inside every sample, and the two ways of collecting
between rounds ("frozen": what was alive after the warm-up is out of the collections' reach; "full": every
collection goes through the whole heap), the interpreter's collector state given back afterwards."""

from __future__ import annotations

import gc

import pytest

from benchmark_loader import load_benchmark

timing = load_benchmark("timing")


def _probe(seen):
    def fn():
        seen.append((gc.isenabled(), gc.get_freeze_count()))
        return len(seen)
    return fn


@pytest.mark.parametrize("collection", timing.COLLECTIONS)
def test_the_samples_run_without_the_collector_and_frozen_only_when_asked(collection):
    assert gc.get_freeze_count() == 0
    was_enabled = gc.isenabled()
    timed = []
    ticks = iter(range(100))
    stats, outs = timing.interleaved_medians({"a": _probe(timed)}, repeats=3, warmup=2,
                                             clock=lambda: float(next(ticks)), collection=collection)
    assert len(timed) == 2 + 3 and outs["a"] == 5  # two warm-up calls, then three timed ones
    inside = timed[2:]
    assert all(not enabled for enabled, _ in inside)  # no collector pause inside a sample
    frozen = [count for _, count in inside]
    if collection == "frozen":
        assert min(frozen) > 0  # the objects alive after the warm-up are frozen out of the collections
    else:
        assert max(frozen) == 0
    assert gc.get_freeze_count() == 0 and gc.isenabled() == was_enabled  # the interpreter's state given back
    assert stats["a"]["samples_s"] == [1.0, 1.0, 1.0] and stats["a"]["repeats"] == 3


def test_the_state_is_given_back_when_a_sample_raises():
    def fails():
        raise RuntimeError("boom")
    with pytest.raises(RuntimeError):
        timing.interleaved_medians({"a": fails}, repeats=2, warmup=0)
    assert gc.get_freeze_count() == 0 and gc.isenabled()


def test_an_unknown_collection_is_refused_by_name():
    with pytest.raises(ValueError, match="collection must be one of frozen, full, got 'cold'"):
        timing.interleaved_medians({"a": lambda: None}, repeats=1, collection="cold")
