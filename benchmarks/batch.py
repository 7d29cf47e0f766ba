"""Batch throughput (``rh-ddp batch``, :mod:`rh_ddp.batch`): the same tasks one after the other in this process
(serial), on a pool of 1 local worker process and on a pool of 2, each as a ratio of throughput to serial, all
measured in one run.

The tasks: a disturbance-scale sweep of the paper's two-link walker (``examples/two_link_walker.toml`` cut to
``--horizon`` steps, ``--max-iter`` iterations and a 5 x 5 grid, so that a task takes a few seconds), one task a
scale. Each round plans every task afresh into a new folder under each engine in turn (interleaved: a busy machine
slows all three alike); times are medians over ``--repeats`` rounds, after one untimed serial round that compiles
this process's kernels. A pool's time includes starting its processes and their kernels' compilation, as a user's
batch does: with few, short tasks that overhead is what the ratio shows. On a machine with two cores, 2 workers
can at best double the throughput.

``python -m benchmarks.batch [--scales 0.25,0.5,0.75,1] [--horizon N] [--max-iter N] [--repeats N] [--json FILE]``
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from rh_ddp import batch
from rh_ddp.sweep import parse_sweep

from .timing import interleaved_medians

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def walker_config(folder: Path, horizon: int, max_iter: int) -> Path:
    """The paper's walker config cut to ``horizon`` steps, ``max_iter`` iterations and a 5 x 5 grid."""
    text = (EXAMPLES / "two_link_walker.toml").read_text()
    for old, new in (("horizon = 300", f"horizon = {horizon}"), ("max_iter = 200", f"max_iter = {max_iter}"),
                     ("grid = 21", "grid = 5")):
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path = folder / "walker.toml"
    path.write_text(text)
    return path


def engines(config: Path, sweep, scratch: Path) -> dict:
    """{engine: a function planning every task of the sweep afresh with it, into a new folder}."""
    rounds = iter(range(10 ** 6))

    def fresh_tasks() -> list:
        tasks = batch.make_tasks([config], scratch / f"round{next(rounds)}", sweep)
        Path(tasks[0].out).parent.mkdir()
        return tasks

    def serial() -> list:
        return [batch.run_task(task) for task in fresh_tasks()]

    def pool(workers: int):
        def run() -> list:
            records = []
            batch.run_on_processes(fresh_tasks(), False, workers, records.append)
            return records
        return run

    return {"serial": serial, "1 worker": pool(1), "2 workers": pool(2)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.batch", description=__doc__.splitlines()[0])
    parser.add_argument("--scales", default="0.25,0.5,0.75,1", help="the disturbance scales, one task each")
    parser.add_argument("--horizon", type=int, default=100)
    parser.add_argument("--max-iter", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", default=None, help="also write the rows as JSON")
    args = parser.parse_args(argv)
    sweep = parse_sweep(f"disturbance.scale={args.scales}")
    with tempfile.TemporaryDirectory(prefix="rh-ddp-bench-batch-") as scratch:
        scratch = Path(scratch)
        config = walker_config(scratch, args.horizon, args.max_iter)
        runs = engines(config, sweep, scratch)
        runs["serial"]()  # compile this process's kernels outside the timings (a pool's workers compile their own)
        stats, outs = interleaved_medians(runs, repeats=args.repeats, warmup=0)
    failed = [r["task"] for records in outs.values() for r in records if r["status"] != "planned"]
    if failed:
        print(f"tasks failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    tasks = len(sweep.values)
    serial = stats["serial"]["median_s"]
    rows = [{"engine": name, "tasks": tasks, "median_s": s["median_s"], "tasks_per_s": tasks / s["median_s"],
             "throughput_vs_serial": serial / s["median_s"], "repeats": s["repeats"]} for name, s in stats.items()]
    print(f"{tasks} tasks (two-link walker, n = {args.horizon}, {args.max_iter} iterations at most, a 5 x 5 grid), "
          f"medians of {args.repeats} rounds")
    head = f"{'engine':<10} {'time [s]':>9} {'tasks/s':>8} {'vs serial':>10}"
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['engine']:<10} {r['median_s']:>9.2f} {r['tasks_per_s']:>8.3f} {r['throughput_vs_serial']:>10.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
