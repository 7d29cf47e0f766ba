"""``python -m benchmarks.support_line RESULT.npz [--grid N]``: for a plan whose contacts after an uncertain impact
lie on one line (point feet: a biped's two, a quadruped's diagonal pair), what D does to the angular momentum about
that line, which no contact force changes (:mod:`rh_ddp.legged.support_line`), beside where each plan falls.

Per method, from its own pre-impact state: the momentum about the line just before and after the nominal impact
(the same: the impulses act on the line), the largest change |ΔL| over an N x N grid on D and where, the capture
point's shift it asks, ΔL / (m √(g h)); then, of the grid's closed-loop rollouts under the method's stored policy,
the least |ΔL| among those that fall and the largest among those that do not, and the grid of falls with ΔL
(docs/zoo.md, Bolt). ``--vertex-plans``: also each vertex's plan made knowing d, and where it puts its centre of mass
over the contacts before the impact (the plans the lower bound is made of prepare for their d there).
"""

from __future__ import annotations

import argparse

import numpy as np
import pinocchio as pin

from rh_ddp.legged.support_line import injected_line_momentum
from rh_ddp.rollout import evaluate
from rh_ddp.sim.replay import load_plan


def report(path: str, grid: int) -> str:
    config, problem, results = load_plan(path)
    ds = problem.disturbance_set.grid(grid)
    lines = [str(path)]
    for method, result in results.items():
        found = injected_line_momentum(problem, result.xs, ds)
        if not found:
            lines.append(f"{method}: no uncertain impact onto contacts on one line")
            continue
        ev = evaluate(problem, result.policy, ds)
        falls = config.falls(ev.xs) if config.falls is not None else np.zeros(len(ds), dtype=bool)
        falls = falls | ~np.isfinite(ev.costs)
        for lm in found:
            change = lm.change[:, 0] if lm.axes.shape[0] == 1 else np.max(np.abs(lm.change), axis=1)
            largest, where = lm.largest()
            shift = np.max(np.abs(lm.capture_shift))
            fell = np.abs(change[falls])
            held = np.abs(change[~falls])
            lines.append(
                f"{method}: impact at step {lm.step} onto {', '.join(lm.frames)} (mass {lm.mass:.4g} kg, centre of "
                f"mass {lm.height:.4g} m above the line): momentum about the line {lm.before[0]:+.4g} kg m^2/s "
                f"before the impact, {lm.nominal[0]:+.4g} after; D changes it by up to {largest:.4g} at "
                f"d=({', '.join(f'{v:+.3g}' for v in where)}): the centre of mass crossing the line "
                f"{largest / (lm.mass * lm.height):.3g} m/s faster or slower, a capture-point shift of "
                f"{100 * shift:.3g} cm")
            lines.append(f"{method}: falls at {int(falls.sum())} of {len(ds)} grid points; least |dL| of a fall "
                         f"{fell.min() if fell.size else float('nan'):.4g}, largest |dL| held "
                         f"{held.max() if held.size else float('nan'):.4g}")
            if ds.shape[1] == 2:
                n = int(round(np.sqrt(len(ds))))
                lines.append("  dL [kg m^2/s] over the grid (rows d_1, columns d_2; F: falls)")
                for i in range(n):
                    lines.append(f"  {ds[i * n, 0]:+.3f} " + " ".join(
                        ("F" if falls[i * n + j] else ".") + f"{change[i * n + j]:+.3f}" for j in range(n)))
    return "\n".join(lines)


def vertex_plans(path: str) -> str:
    """Each vertex's plan made knowing d (HS-DDP with d fixed, warm-started from each stored plan, as the lower bound
    solves it; the converged one of least cost): its status, cost and where its centre of mass is over the impact
    contacts just before the impact, beside each stored plan's; what a plan that knows d prepares before the
    touchdown."""
    from rh_ddp.solver import solve

    config, problem, results = load_plan(path)
    seg = problem.uncertain_resets[0]
    mode = problem.nodes[seg.lo + 1].dynamics
    model = mode.model
    data = model.createData()

    def offset(x):
        q = x[:model.nq]
        pin.framesForwardKinematics(model, data, q)
        feet = np.array([data.oMf[model.getFrameId(f)].translation for f in mode.contact_frames])
        return pin.centerOfMass(model, data, q) - feet.mean(axis=0)

    lines = [f"the centre of mass over the mean of {', '.join(mode.contact_frames)} at x_m (step {seg.lo}), m:"]
    for method, result in results.items():
        lines.append(f"  {method}: {np.array2string(offset(result.xs[seg.lo]), precision=4)}")
    for d in problem.scenario_vertices():
        known = problem.with_fixed_disturbance(d[seg.columns], 0)
        solved = [(method, solve(known, warm_start=result, options=config.hs_options))
                  for method, result in results.items()]
        # the least cost of the converged solves (as the bound keeps it), else of any
        method, r = min(solved, key=lambda mr: (not mr[1].converged, mr[1].worst_cost))
        lines.append(f"  d = ({', '.join(f'{v:+.3g}' for v in d)}) known, from {method}'s plan: {r.status.value}, "
                     f"cost {r.worst_cost:.4g}, {np.array2string(offset(r.xs[seg.lo]), precision=4)}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.support_line", description=__doc__.split("\n\n")[0])
    parser.add_argument("result", help="a result file of rh-ddp plan")
    parser.add_argument("--grid", type=int, default=11, help="points per axis of the grid on D (default 11)")
    parser.add_argument("--vertex-plans", action="store_true",
                        help="also solve each vertex knowing d and print where its centre of mass is at the impact")
    args = parser.parse_args(argv)
    print(report(args.result, args.grid))
    if args.vertex_plans:
        print(vertex_plans(args.result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
