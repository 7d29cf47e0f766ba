"""``python -m benchmarks.x0_box CONFIG RESULT [RESULT ...]``: plans stored by ``rh-ddp plan`` verified over D × the
initial-state box of ``CONFIG`` (``[initial_state] uncertainty``, :mod:`rh_ddp.initial_state_box`).

Each RESULT's HS-DDP and RH-DDP policies are searched as ``rh-ddp plan`` searches a plan (:func:`rh_ddp.verify.verify`:
the config's grid over D at δ = 0 and at each vertex of the box, the edges, interior points and the local ascent over
D × the box), so a plan made without the box (``examples/solo12_landing.toml``) and one made with it
(``examples/solo12_landing_x0box.toml``) are compared on the same set. One row a result and method: the verified
worst cost and where (d, and δ's non-zero components), falls, the limits' worst values, and the growth of a 1e-6
x0 error to the first touchdown (:func:`rh_ddp.rollout.perturbation_growth`).
"""

from __future__ import annotations

import argparse
import sys

from rh_ddp.config import load_config
from rh_ddp.plan import limits_of, load_plan_results
from rh_ddp.plan_report import delta_text, point_text
from rh_ddp.rollout import perturbation_growth
from rh_ddp.verify import verify


def rows(config_path: str, result_paths: list[str], methods=("hs-ddp", "rh-ddp")) -> list[dict]:
    """One record a result file and method: what the verification over D × the config's box found."""
    config = load_config(config_path)
    problem = config.problem
    if problem.x0_box is None:
        raise SystemExit(f"{config_path} declares no [initial_state] uncertainty.")
    limits = limits_of(config)
    grid = problem.disturbance_set.grid(config.grid_points)
    out = []
    for path in result_paths:
        results, _ = load_plan_results(path)
        for method, result in results.items():
            if method not in methods:
                continue
            found = verify(problem, result.policy, limits, grid, config.falls)
            worst = found.worst_cost()
            growth = perturbation_growth(problem, result.policy)
            out.append({"result": path, "method": method, "worst": worst, "falls": found.falls(),
                        "limits": {limit.name: found.worst_of(limit)[0] for limit in limits},
                        "growth_at_touchdown": growth["at_first_touchdown"]})
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.x0_box", description=__doc__.split("\n\n")[0])
    parser.add_argument("config", help="the config whose [initial_state] uncertainty and D are searched")
    parser.add_argument("results", nargs="+", help="result files of rh-ddp plan")
    parser.add_argument("--method", choices=("hs-ddp", "rh-ddp"), help="only this method's policy")
    args = parser.parse_args(argv)
    methods = (args.method,) if args.method else ("hs-ddp", "rh-ddp")
    for r in rows(args.config, args.results, methods):
        w = r["worst"]
        limits = ", ".join(f"{k} {v:.3g}" for k, v in r["limits"].items())
        print(f"{r['result']} {r['method']}: verified worst {w['cost']:.4g} at d = {point_text(w['d'])}, "
              f"{delta_text(w['x0_delta'])} over {w['points_tried']} rollouts; falls {r['falls']}; {limits}; "
              f"a 1e-6 x0 error grows {r['growth_at_touchdown']:.3g}x by the first touchdown")
    return 0


if __name__ == "__main__":
    sys.exit(main())
