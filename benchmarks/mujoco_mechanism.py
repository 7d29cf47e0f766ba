"""``python -m benchmarks.mujoco_mechanism [--only PATTERN] [--grid N] [--contact-time-constant S] [--compressions]``:
where a plan's MuJoCo cost comes from, HS-DDP's against RH-DDP's (docs/mujoco.md, "Why").

Each listed config is planned with ``[solver] feedback = "as-solved"`` (the solver's own gains), and each method's
policy replayed in MuJoCo as ``rh-ddp simulate`` replays it (:class:`rh_ddp.sim.run.PolicyRunner`, over the grid of
D, on the plan's ground and on a ground raised and lowered by 2 cm) with its stance gains executed these ways:

- ``as-solved``: the Riccati recursion's gains;
- ``contact-consistent``: K_v (I − P) at every stance node, the stance contacts' velocity projected off, what
  ``[solver] feedback = "auto"`` stores unless it verifies worse
  (:func:`rh_ddp.legged.contact_feedback.without_contact_velocity_feedback`);
- ``positions too``: also K_q (I − P_p), the contact points' displacement projected off the position gains
  (:func:`rh_ddp.legged.contact_feedback.contact_position_maps`; not a policy the package stores);
- ``ff X + gains Y`` (when both are trajectories with gains): one method's references and feed-forward with the other
  method's contact-consistent gains, to tell the gains' share from the trajectory's.

Per execution: MuJoCo's worst and nominal task cost (:func:`rh_ddp.sim.report.task_costs` of MuJoCo's samples), the
plan's own worst and nominal over the same grid, MuJoCo's cost at its worst d split into the flight (k < m), the
first post-impact sample (X[m+1], MuJoCo's state at the detected touchdown), the next four steps, the rest and the
terminal cost, and MuJoCo's worst cost on the ground raised and lowered by 2 cm. Per plan: the speed of its joints
in its pre-impact state x̄_m, which its impact map removes and its cost never sees. ``--contact-time-constant``
replays everything on a stiffer (or softer) MuJoCo contact (the ``solref`` time constant of every geom; MuJoCo's
default 0.02 s).

``--compressions`` instead solves each config's HS-DDP and RH-DDP (:func:`rh_ddp.plan.solve_config`, no refinement
and no tie-break) and replays, contact-consistent, every compression of RH-DDP's last tree policy that
:meth:`rh_ddp.solvers.epigraph.ScenarioTreeSolver.compress` tried, each with its check objective and how far its
gains are from the worst leaf's own (:func:`rh_ddp.solvers.epigraph.least_changed` keeps the nearest of those that
tie): what the plan's model cannot tell apart, measured in MuJoCo.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ("examples/zoo/anymal_landing.toml", "examples/solo12_landing_limits.toml", "examples/solo12_landing.toml",
           "examples/zoo/talos_legs_landing.toml")
MODEL_TOLERANCE = {"examples/zoo/talos_legs_landing.toml": 1e-2}  # benchmarks.mujoco_replay says why


def as_solved(text: str) -> str:
    """The config's text with ``[solver] feedback = "as-solved"`` (any feedback key it had replaced)."""
    text = re.sub(r'(?m)^\s*feedback\s*=.*\n', "", text)
    if re.search(r"(?m)^\[solver\]\s*$", text):
        return re.sub(r"(?m)^\[solver\]\s*$", '[solver]\nfeedback = "as-solved"', text, count=1)
    return text + '\n[solver]\nfeedback = "as-solved"\n'


OFFSETS = (0.02, -0.02)


def positions_too(problem, policy):
    """``policy`` (contact-consistent) with K_q (I − P_p) at every stance node as well."""
    from rh_ddp.legged.contact_feedback import contact_position_maps, stance_nodes

    model, nq, nv = problem.state.model, problem.state.nq, problem.state.nv
    Ks = np.array(policy.Ks, dtype=float, copy=True)
    xs = np.asarray(policy.xs)
    leaves = [(xs, Ks)] if Ks.ndim == 3 else [(xs[i], Ks[i]) for i in range(Ks.shape[0])]
    for x_leaf, K_leaf in leaves:
        for k, frames, kind in stance_nodes(problem):
            _, P_p = contact_position_maps(model, x_leaf[k][:nq], frames, kind)
            K_leaf[k][:, :nv] = K_leaf[k][:, :nv] @ (np.eye(nv) - P_p)
    return dataclasses.replace(policy, Ks=Ks)


def step_costs(problem, X: np.ndarray, U: np.ndarray) -> np.ndarray:
    """(n+1,): each stage node's task cost at its step (0 at reset nodes), the terminal cost last."""
    from rh_ddp.penalties import task_cost

    out = np.zeros(problem.horizon + 1)
    for seg in problem.segments:
        if seg.node.has_control:
            cost = task_cost(seg.node.cost)
            for k in range(seg.lo, seg.hi):
                out[k] = float(np.asarray(cost.value(X[None, k:k + 1], U[None, k:k + 1])).sum())
    out[-1] = float(np.asarray(problem.terminal_cost.value(X[None, -1]))[0])
    return out


def split(problem, costs: np.ndarray) -> dict:
    m = problem.reset_steps[0]
    return {"flight": costs[:m].sum(), "first post-impact sample": costs[m + 1],
            "next 4": costs[m + 2:m + 6].sum(), "rest": costs[m + 6:-1].sum(), "terminal": costs[-1]}


def replay(sim, problem, policy, ds, nominal: int) -> dict:
    from rh_ddp.rollout import evaluate
    from rh_ddp.sim.report import task_costs
    from rh_ddp.sim.run import PolicyRunner

    runner = PolicyRunner(sim, problem, policy)
    offsets = {}
    for h in OFFSETS:
        shifted = [runner.run(d, terrain_offset=h) for d in ds]
        X, U = np.stack([r.xs for r in shifted]), np.stack([r.us for r in shifted])
        offsets[h] = float(task_costs(problem, X, U).max())
    runs = [runner.run(d) for d in ds]
    X, U = np.stack([r.xs for r in runs]), np.stack([r.us for r in runs])
    costs = task_costs(problem, X, U)
    model = evaluate(problem, policy, ds)
    model_costs = task_costs(problem, model.xs, model.us)
    worst = int(np.argmax(costs))
    parts = split(problem, step_costs(problem, X[worst], U[worst])) if np.isfinite(costs[worst]) else {}
    return {"worst": float(costs[worst]), "at": ds[worst], "nominal": float(costs[nominal]),
            "model worst": float(model_costs.max()), "model nominal": float(model_costs[nominal]), "parts": parts,
            "offsets": offsets,
            "diverged": int(sum(r.diverged or r.missed_touchdown for r in runs))}


def pre_impact_joint_speed(problem, policy) -> float:
    """‖q̇‖ of the joints (the velocity past the free base) in the plan's pre-impact state x̄_m, the largest over
    the leaves of an adaptive policy."""
    m, nq = problem.reset_steps[0], problem.state.nq
    xs = np.asarray(policy.xs)
    xs = xs[None] if xs.ndim == 2 else xs
    base = problem.state.nv - problem.nu
    return float(max(np.linalg.norm(x[m][nq + base:]) for x in xs))


def diagnose(rel: str, grid: int, time_constant: float | None) -> list[str]:
    from rh_ddp.config import parse_config
    from rh_ddp.legged.contact_feedback import without_contact_velocity_feedback
    from rh_ddp.plan import plan
    from rh_ddp.sim.replay import grid_of, load_plan, sim_model_of

    path = ROOT / rel
    config = parse_config(as_solved(path.read_text()), base_dir=path.parent, source=str(path))
    with tempfile.TemporaryDirectory() as folder:
        result = Path(folder) / "plan.npz"
        plan(path, result, config=config)
        config, problem, results = load_plan(result)
    sim = sim_model_of(config, problem, MODEL_TOLERANCE.get(rel))
    if time_constant is not None:
        sim.mj_model.geom_solref[:, 0] = time_constant
    ds, nominal = grid_of(problem, grid)
    lines = [f"{Path(rel).stem}: {len(ds)} points of D, MuJoCo contact time constant "
             f"{float(sim.mj_model.geom_solref[0, 0]):g} s"]
    consistent = {}
    for method, result in results.items():
        solved = result.policy
        consistent[method] = without_contact_velocity_feedback(problem, solved)
        lines.append(f"  {method}: pre-impact joint speed |q̇(x̄_m)| {pre_impact_joint_speed(problem, solved):.3g}")
        for label, policy in (("as-solved", solved), ("contact-consistent", consistent[method]),
                              ("positions too", positions_too(problem, consistent[method]))):
            lines.append(_line(f"{method} {label}", replay(sim, problem, policy, ds, nominal)))
    hs, rh = consistent["hs-ddp"], consistent["rh-ddp"]
    if np.asarray(hs.Ks).ndim == 3 and np.asarray(rh.Ks).ndim == 3:
        from rh_ddp.rollout import Policy

        for label, policy in (("ff rh-ddp + gains hs-ddp", Policy(rh.xs, rh.us, hs.Ks)),
                              ("ff hs-ddp + gains rh-ddp", Policy(hs.xs, hs.us, rh.Ks))):
            lines.append(_line(label, replay(sim, problem, policy, ds, nominal)))
    sim.set_ground(sim.ground_height)
    return lines


def compressions(rel: str, grid: int) -> list[str]:
    """Every compression RH-DDP's final tree policy was offered, replayed in MuJoCo (``--compressions``)."""
    from rh_ddp.config import load_config
    from rh_ddp.legged.contact_feedback import without_contact_velocity_feedback
    from rh_ddp.plan import solve_config
    from rh_ddp.sim.replay import grid_of, sim_model_of
    from rh_ddp.solvers import epigraph

    offered, compressed = [], epigraph.ScenarioTreeSolver._compressed
    compress = epigraph.ScenarioTreeSolver.compress

    def recording_compress(solver, it, Ks):
        offered.append([])
        return compress(solver, it, Ks)

    def recording(solver, it, Ks, rcond, fit):
        policy = compressed(solver, it, Ks, rcond, fit)
        w = it.w - it.w % solver.copies
        offered[-1].append((rcond, bool(fit.all()), solver.check_objective(policy),
                            float(np.linalg.norm((np.asarray(policy.Ks) - Ks[w]).ravel())), policy))
        return policy

    config = load_config(ROOT / rel)
    epigraph.ScenarioTreeSolver.compress, epigraph.ScenarioTreeSolver._compressed = recording_compress, recording
    try:
        results = solve_config(config)
    finally:
        epigraph.ScenarioTreeSolver.compress, epigraph.ScenarioTreeSolver._compressed = compress, compressed
    problem = config.problem
    sim = sim_model_of(config, problem, MODEL_TOLERANCE.get(rel))
    ds, nominal = grid_of(problem, grid)
    rh = results["rh-ddp"]
    lines = [f"{Path(rel).stem}: {len(ds)} points of D; RH-DDP {rh.status.value}, worst {rh.worst_cost:.7g}, stored "
             f"policy {rh.policy_kind}"]
    for method, result in results.items():
        lines.append(_line(f"{method} (as solved)", replay(sim, problem, without_contact_velocity_feedback(
            problem, result.policy), ds, nominal)))
    seen = []
    for rcond, every, value, change, policy in (offered[-1] if offered else []):
        if any(np.array_equal(policy.Ks, K) for K in seen):
            continue
        seen.append(policy.Ks)
        label = f"rcond {rcond:g}, {'every branch' if every else 'weighed'}: check {value:.7g}, from K_w {change:.3g}"
        lines.append(_line(label, replay(sim, problem, without_contact_velocity_feedback(problem, policy), ds,
                                         nominal)))
    return lines


def _line(label: str, r: dict) -> str:
    parts = ", ".join(f"{k} {v:.3g}" for k, v in r["parts"].items())
    offsets = ", ".join(f"{h * 100:+g} cm {v:.4g}" for h, v in r["offsets"].items())
    return (f"  {label:32s} MuJoCo worst {r['worst']:.4g} at d = {np.round(r['at'], 3).tolist()}, nominal "
            f"{r['nominal']:.4g}, diverged {r['diverged']} | plan's model worst {r['model worst']:.4g}, nominal "
            f"{r['model nominal']:.4g} | MuJoCo's worst: {parts} | MuJoCo's worst on a ground {offsets}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.mujoco_mechanism",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="", help="the configs whose path contains one of these (comma-separated)")
    parser.add_argument("--grid", type=int, default=3, help="points per axis of D (default 3)")
    parser.add_argument("--contact-time-constant", type=float, default=None,
                        help="MuJoCo's contact solref time constant, s (default: the model's, 0.02)")
    parser.add_argument("--compressions", action="store_true",
                        help="replay every compression RH-DDP's tree policy was offered instead (module docstring)")
    args = parser.parse_args(argv)
    for rel in CONFIGS:
        if any(part in rel for part in args.only.split(",")):
            lines = (compressions(rel, args.grid) if args.compressions
                     else diagnose(rel, args.grid, args.contact_time_constant))
            for line in lines:
                print(line, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
