"""``python -m benchmarks.pd_warm_start [CONFIG ...]``: the PD warm start's gains as each config gives them against
``warm_start_gains = "auto"`` (:func:`rh_ddp.legged.pd_warm_start`), on every shipped config with
``warm_start = "pd"`` (default: ``examples/*.toml`` and ``examples/zoo/*.toml``).

For each config and each of the two gains, one row: whether the warm start's own rollout (the nominal problem,
d = 0) breaks the config's fall rule, the base's lowest height in it, and HS-DDP's nominal plan from it as
``rh-ddp plan`` stages it (:func:`rh_ddp.plan.solve_nominal`): its status, iterations (the staged solve's first
stage, without the contact-force limits, in brackets) and cost. A config that gives no gains is run once
("auto" is its own). Nothing is written.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

from rh_ddp.config import parse_config
from rh_ddp.plan import solve_nominal

ROOT = Path(__file__).resolve().parents[1]
GAINS = re.compile(r"^warm_start_gains\s*=.*$", re.MULTILINE)


def pd_configs() -> list[Path]:
    """The shipped configs whose HS-DDP starts from the PD warm start."""
    paths = sorted((ROOT / "examples").glob("*.toml")) + sorted((ROOT / "examples" / "zoo").glob("*.toml"))
    return [p for p in paths if tomllib.loads(p.read_text()).get("solver", {}).get("warm_start") == "pd"]


def with_auto_gains(text: str) -> str:
    """The config's text with ``warm_start_gains = "auto"`` (its own line replaced, or the default)."""
    return GAINS.sub('warm_start_gains = "auto"', text)


def warm_start_rollout(config) -> np.ndarray:
    """The nominal problem's states under the warm start's controls (n+1, nx)."""
    p = config.nominal_problem
    us = config.warm_start(p)
    xs = [p.x0]
    with np.errstate(all="ignore"):
        for k, node in enumerate(p.nodes):
            x = xs[-1]
            xs.append(node.reset.apply(x, np.zeros(node.reset.nd)) if not node.has_control
                      else node.dynamics.step(x, us[k]))
    return np.array(xs)


def row(path: Path, text: str, label: str) -> dict:
    config = parse_config(text, base_dir=path.parent, source=str(path))
    xs = warm_start_rollout(config)
    finite = bool(np.all(np.isfinite(xs)))
    falls = (not finite) or (config.falls is not None and bool(config.falls(xs[None])[0]))
    start = time.perf_counter()
    hs = solve_nominal(config)
    first = re.search(r"without the contact-force limits: (\S+) after (\d+) iterations", hs.message)
    return dict(config=path.relative_to(ROOT).as_posix(), gains=label, warm_start_falls=falls,
                lowest_base=float(np.nanmin(xs[:, 2])) if finite else float("nan"), status=hs.status.value,
                iterations=hs.iterations, first_stage=None if first is None else (first[1], int(first[2])),
                cost=hs.worst_cost, seconds=time.perf_counter() - start)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.pd_warm_start", description=__doc__.split("\n\n")[0])
    parser.add_argument("configs", nargs="*", type=Path, help="configs (default: every shipped PD-warm-started one)")
    args = parser.parse_args(argv)
    paths = [p.resolve() for p in args.configs] or pd_configs()
    print(f"{'config':38s} {'gains':12s} {'ws falls':8s} {'low z':>7s}  {'HS-DDP':18s} {'it.':>9s} {'cost':>10s}"
          f" {'s':>6s}")
    for path in paths:
        text = path.read_text()
        given = tomllib.loads(text).get("solver", {}).get("warm_start_gains")
        cases = [(text, "auto" if given in (None, "auto") else str(list(given)))]
        if given not in (None, "auto"):
            cases.append((with_auto_gains(text), "auto"))
        for case_text, label in cases:
            r = row(path, case_text, label)
            it = f"{r['iterations']}" + ("" if r["first_stage"] is None else f" [{r['first_stage'][1]}]")
            status = r["status"] + ("" if r["first_stage"] is None or r["first_stage"][0] == "converged"
                                    else f" [{r['first_stage'][0]}]")
            print(f"{r['config']:38s} {r['gains']:12s} {'yes' if r['warm_start_falls'] else 'no':8s} "
                  f"{r['lowest_base']:7.3f}  {status:18s} {it:>9s} {r['cost']:10.6g} {r['seconds']:6.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
