"""Issue 16 on the two-link walker, in one process: ``python -m benchmarks.crocoddyl_walker`` (the ``bench`` extra:
crocoddyl 3.2.1 beside pin 4.0.0; with rh-ddp's compiled node built against that pin, see the README).

1. HS-DDP per iteration: rh-ddp's :func:`rh_ddp.solve` on ``make_walker_problem("paper", robust=False)`` against
   Crocoddyl's ``SolverDDP`` on Crocoddyl's own equivalent problem, built from the same URDF with its compiled
   models (``crocoddyl_walker_problem``), the target rh-ddp ≤ 2.0 × Crocoddyl. Both start from zero torques and
   run the same fixed number of iterations (rh-ddp's converged count by default; Crocoddyl with ``th_stop`` =
   1e-300, it must be positive, so that it runs exactly that many), ``nthreads = 1``; per iteration = wall time
   of the solve / iterations, medians of interleaved repeats (:func:`benchmarks.timing.interleaved_medians`). rh-ddp's solve includes its
   warm-start rollout; Crocoddyl's is handed the rollout of the warm start.
2. RH-DDP per iteration against HS-DDP per iteration (both rh-ddp, the same walker task with D = [−0.2, 0.2]²,
   v = 4 vertices, and with D = {0}), the target (1 + v/2)×. Per iteration as wall / iterations (HS-DDP's 3
   iterations carry its set-up, RH-DDP's ~85 share theirs) and, beside it, the median interval between successive
   iteration callbacks (the set-up left out of both).

Crocoddyl's problem, node by node (rh-ddp's n = 300 nodes, the reset at node m = 1):

- model: the URDF with its two hip sliders replaced by one composite joint (PX then PZ) named ``root_joint``,
  which is the same kinematic tree, masses and inertias (checked here: RNEA, CRBA and the frames agree to 0),
  so that Crocoddyl's compiled ``ActuationModelFloatingBase`` actuates exactly the two hip joints, as rh-ddp does;
- node 0: ``IntegratedActionModelEuler(DifferentialActionModelContactFwdDynamics)`` with ``ContactModel2D`` on
  ``stance_foot`` at rh-ddp's anchor, gains (ω², 2ω), ω = 20; running cost 1e-3 |u|² (Crocoddyl's ½ and its Δt on
  the running cost folded into the weight);
- node 1: ``ActionModelImpulseFwdDynamics`` with ``ImpulseModel3D`` on ``swing_foot`` (LOCAL_WORLD_ALIGNED; the
  planar robot's y row of J is zero, so JMinvJt is singular: ``JMinvJt_damping`` = 1e-12, which gives rh-ddp's
  rigid impact velocity to ~6e-12), no cost (rh-ddp drops the stage cost at the reset too);
- nodes 2..299: as node 0 with ``ContactModel2D`` on ``swing_foot`` at rh-ddp's post-impact anchor (the touchdown
  point): Crocoddyl cannot relabel the legs, so its state stays in the pre-impact labels after the heel strike;
- terminal: rh-ddp's l_f carried into those labels, Q_f' = Tᵀ Q_f T with T = blkdiag(R, R) (R the relabelling;
  T x_ref = x_ref), as a state residual under a full-matrix quadratic activation — a Python
  ``ActivationModelAbstract``, the one Python piece, on the one terminal node (Crocoddyl's activations are
  diagonal).

Where the two problems differ (not the same optimum, the same structure and sizes):

- rh-ddp's reset is the rigid impact, then the relabelling, then the paper's disturbance map at d = 0 (v_x and θ̇2
  scaled by 0.8) and the "keep" projection onto the new stance foot; Crocoddyl's is the rigid impact alone (no
  0.8: its walker keeps more energy);
- after the impact, rh-ddp's controls are torques on the relabelled coordinates, u_rh, where Crocoddyl's are on
  the pre-impact labels, τ = R_hᵀ u_rh with R_h = [[1, −1], [0, −1]]: the same actuated directions, but the cost
  1e-3 |τ|² is 1e-3 u_rhᵀ [[2, 1], [1, 1]] u_rh in rh-ddp's terms, not 1e-3 |u_rh|²;
- Crocoddyl's Euler is semi-implicit (q_{k+1} from v_{k+1}), rh-ddp's explicit, so Crocoddyl's x_1 (the state at
  the impact) depends on u_0 and the foot is not exactly at the touchdown anchor;
- ``ContactModel2D`` takes the Baumgarte position error in the foot's local axes, rh-ddp in the world's (they agree
  on the anchor; see benchmarks.crocoddyl_nodes);
- the line searches and regularisation differ (Crocoddyl tries step lengths 1, 1/2, ... and its own μ schedule),
  so an "iteration" does a different number of rollouts on each side; the table gives both solvers' costs.
"""

from __future__ import annotations

import argparse
import time
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin

from rh_ddp import SolverOptions, compiled, solve

from .report import report
from .timing import interleaved_medians, paired_ratio_median

TARGET = 2.0
IMPULSE_DAMPING = 1e-12


def hip_actuated_model(urdf_path: str) -> pin.Model:
    """The walker's URDF with the sliders ``hip_x``, ``hip_z`` as one composite root joint (PX, PZ) named
    ``root_joint``: the same q = [p_x, p_z, θ1, θ2], and Crocoddyl's ActuationModelFloatingBase then leaves exactly
    those two unactuated."""
    root = ET.parse(urdf_path).getroot()
    for joint in list(root.findall("joint")):
        if joint.get("name") in ("hip_x", "hip_z"):
            root.remove(joint)
    for link in list(root.findall("link")):
        if link.get("name") in ("world", "hip_x_slider"):
            root.remove(link)
    sliders = pin.JointModelComposite(pin.JointModelPX())
    sliders.addJoint(pin.JointModelPZ())
    return pin.buildModelFromXML(ET.tostring(root, encoding="unicode"), sliders, "root_joint")


def _check_same_model(model: pin.Model, ref: pin.Model) -> float:
    """Largest gap in RNEA, CRBA and the feet's and hip's placements at a few random states (0 when the same)."""
    d, dr = model.createData(), ref.createData()
    rng = np.random.default_rng(0)
    gap = 0.0
    for _ in range(5):
        q, v, a = rng.standard_normal(ref.nq), rng.standard_normal(ref.nv), rng.standard_normal(ref.nv)
        gap = max(gap, np.abs(pin.rnea(model, d, q, v, a) - pin.rnea(ref, dr, q, v, a)).max(),
                  np.abs(pin.crba(model, d, q) - pin.crba(ref, dr, q)).max())
        pin.framesForwardKinematics(model, d, q)
        pin.framesForwardKinematics(ref, dr, q)
        for f in ("stance_foot", "swing_foot", "hip"):
            gap = max(gap, np.abs(d.oMf[model.getFrameId(f)].homogeneous
                                  - dr.oMf[ref.getFrameId(f)].homogeneous).max())
    return float(gap)


def crocoddyl_walker_problem(problem):
    """Crocoddyl's own equivalent of rh-ddp's walker paper problem (module docstring): a ShootingProblem with
    ``nthreads = 1``, and a dict of facts about it."""
    import crocoddyl

    from rh_ddp.robots import two_link_walker as walker

    model = hip_actuated_model(walker.default_urdf_path())
    model_gap = _check_same_model(model, walker.robot().model)
    if not model_gap <= 1e-12:
        raise AssertionError(f"the hip-actuated walker model differs from rh-ddp's by {model_gap:.2e}")
    state = crocoddyl.StateMultibody(model)
    actuation = crocoddyl.ActuationModelFloatingBase(state)
    nu = actuation.nu
    assert nu == problem.nu == 2
    dt = walker.DT
    m = problem.reset_steps[0]
    assert m == 1 and len(problem.reset_steps) == 1
    before_mode, after_mode = problem.nodes[0].dynamics, problem.nodes[m + 1].dynamics
    # rh-ddp's Baumgarte gains (K_p = ω², K_d = 2ω, ω = 20), the same before and after the impact
    gains = np.array([before_mode.Kp, before_mode.Kd])
    assert (after_mode.Kp, after_mode.Kd) == (before_mode.Kp, before_mode.Kd)
    anchor_before = np.asarray(before_mode.anchors[0], dtype=float)
    anchor_after = np.asarray(after_mode.anchors[0], dtype=float)
    torque = walker.PAPER_WEIGHTS["torque"]

    def running(frame: str, anchor) -> "crocoddyl.IntegratedActionModelEuler":
        contacts = crocoddyl.ContactModelMultiple(state, nu)
        contacts.addContact(frame, crocoddyl.ContactModel2D(state, model.getFrameId(frame), anchor, nu, gains))
        costs = crocoddyl.CostModelSum(state, nu)
        # Crocoddyl: Δt · w · ½|u|²; rh-ddp: r |u|² per node
        costs.addCost("torque", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControl(state, nu)),
                      2.0 * torque / dt)
        dam = crocoddyl.DifferentialActionModelContactFwdDynamics(state, actuation, contacts, costs, 0.0, True)
        return crocoddyl.IntegratedActionModelEuler(dam, dt)

    class FullQuadratic(crocoddyl.ActivationModelAbstract):
        """a(r) = rᵀ W r (Crocoddyl's own quadratic activations are diagonal)."""

        def __init__(self, W):
            crocoddyl.ActivationModelAbstract.__init__(self, W.shape[0])
            self.W = np.asarray(W, dtype=float)
            self.W2 = 2.0 * self.W

        def calc(self, data, r):
            data.a_value = float(r @ self.W @ r)

        def calcDiff(self, data, r):
            data.Ar[:] = self.W2 @ r
            data.Arr[:, :] = self.W2

    T = np.kron(np.eye(2), walker.RELABEL)
    Qf = T.T @ walker.terminal_weight_matrix(walker.PAPER_WEIGHTS) @ T
    x_ref = T @ walker.X_REF
    contacts = crocoddyl.ContactModelMultiple(state, nu)
    contacts.addContact(walker.SWING_FOOT, crocoddyl.ContactModel2D(
        state, model.getFrameId(walker.SWING_FOOT), anchor_after, nu, gains))
    costs = crocoddyl.CostModelSum(state, nu)
    activation = FullQuadratic(Qf)
    costs.addCost("terminal", crocoddyl.CostModelResidual(
        state, activation, crocoddyl.ResidualModelState(state, x_ref, nu)), 1.0)
    terminal = crocoddyl.IntegratedActionModelEuler(
        crocoddyl.DifferentialActionModelContactFwdDynamics(state, actuation, contacts, costs, 0.0, True), 0.0)

    impulses = crocoddyl.ImpulseModelMultiple(state)
    impulses.addImpulse(walker.SWING_FOOT, crocoddyl.ImpulseModel3D(
        state, model.getFrameId(walker.SWING_FOOT), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED))
    impulse = crocoddyl.ActionModelImpulseFwdDynamics(state, impulses, crocoddyl.CostModelSum(state, 0), 0.0,
                                                      IMPULSE_DAMPING, True)
    before = running(walker.STANCE_FOOT, anchor_before)
    after = running(walker.SWING_FOOT, anchor_after)
    models = [before] * m + [impulse] + [after] * (problem.horizon - m - 1)
    shooting = crocoddyl.ShootingProblem(np.asarray(problem.x0, dtype=float), models, terminal)
    shooting.nthreads = 1
    # the costs as rh-ddp's: a running node's at a random (x, u), the terminal one's at x against l_f(T x)
    rng = np.random.default_rng(1)
    x, u = rng.standard_normal(8), rng.standard_normal(nu)
    d = before.createData()
    before.calc(d, x, u)
    running_gap = abs(d.cost - problem.nodes[0].cost.value(x, u))
    d = terminal.createData()
    terminal.calc(d, x)
    terminal_gap = abs(d.cost - problem.terminal_cost.value(T @ x)) / abs(problem.terminal_cost.value(T @ x))
    if not (running_gap <= 1e-12 and terminal_gap <= 1e-12):
        raise AssertionError(f"Crocoddyl's walker costs differ from rh-ddp's: running {running_gap:.2e}, terminal "
                             f"{terminal_gap:.2e} (relative)")
    shooting.keep = (activation, models, terminal)  # the Python activation stays alive beside the problem
    facts = {"nodes": len(models), "model_gap": model_gap, "nu": nu, "anchor_before": anchor_before.tolist(),
             "anchor_after": anchor_after.tolist(), "gains": gains.tolist(), "impulse_damping": IMPULSE_DAMPING}
    return shooting, facts


class CrocoddylWalker:
    """SolverDDP on :func:`crocoddyl_walker_problem`, from zero torques, a fixed number of iterations."""

    def __init__(self, problem, iterations: int):
        import crocoddyl

        self.problem, self.facts = crocoddyl_walker_problem(problem)
        self.solver = crocoddyl.SolverDDP(self.problem)
        self.us0 = [np.zeros(model.nu) for model in self.problem.runningModels]
        self.xs0 = self.problem.rollout(self.us0)
        self.iterations = iterations
        self.cost0 = float(self.problem.calc(self.xs0, self.us0))

    def solve(self):
        self.solver.th_stop = 1e-300  # (it must be > 0) never "converged": exactly `iterations` iterations
        self.solver.solve(self.xs0, self.us0, self.iterations, True)
        return int(self.solver.iter), float(self.solver.cost)

    def solve_converged(self, th_stop: float = 1e-9, max_iter: int = 200):
        """To Crocoddyl's own convergence (its problem has no 0.8 at the impact and takes more iterations)."""
        self.solver.th_stop = th_stop
        self.solver.solve(self.xs0, self.us0, max_iter, True)
        return int(self.solver.iter), float(self.solver.cost)


class _Stamps:
    """An rh-ddp iteration callback recording when each iteration ended."""

    def __init__(self):
        self.t = []

    def __call__(self, info):
        self.t.append(time.perf_counter())


def _rh(problem, max_iter: int | None):
    def run():
        stamps = _Stamps()
        t0 = time.perf_counter()
        res = solve(problem, options=SolverOptions(robust_model="lse") if max_iter is None else  # the paper's
                    SolverOptions(robust_model="lse", max_iter=max_iter),
                    callback=stamps)
        gaps = np.diff(stamps.t)
        return {"iterations": res.iterations, "cost": float(res.worst_cost), "status": str(res.status.value),
                "first_iteration_s": stamps.t[0] - t0 if stamps.t else float("nan"),
                "interval_s": float(np.median(gaps)) if len(gaps) else float("nan")}
    return run


def crocoddyl_walker_benchmark(repeats: int = 5, iterations: int | None = None) -> dict:
    from rh_ddp.robots import two_link_walker as walker

    hs = walker.make_walker_problem("paper", robust=False)
    rh = walker.make_walker_problem("paper", robust=True)
    v = rh.nodes[rh.reset_steps[0]].disturbances.num_vertices
    converged = solve(hs)
    if not converged.converged:
        raise RuntimeError(f"rh-ddp's HS-DDP on the walker did not converge: {converged.message}")
    K = converged.iterations if iterations is None else int(iterations)
    croc = CrocoddylWalker(hs, K)
    fns = {"rh_hs": _rh(hs, K), "crocoddyl": croc.solve, "rh_hs_converged": _rh(hs, None),
           "rh_rh_converged": _rh(rh, None), "crocoddyl_converged": croc.solve_converged}
    stats, outs = interleaved_medians(fns, repeats)

    def per_it(name, iters):
        return stats[name]["median_s"] / max(iters, 1)

    it_c, cost_c = outs["crocoddyl"]
    it_cc, cost_cc = outs["crocoddyl_converged"]
    rh_per = per_it("rh_hs", outs["rh_hs"]["iterations"])
    croc_per = per_it("crocoddyl", it_c)
    # per-round ratio of the fixed-count solves (both members of a pair see the same load)
    paired = paired_ratio_median(stats, "rh_hs", "crocoddyl") * it_c / max(outs["rh_hs"]["iterations"], 1)
    hs_conv = per_it("rh_hs_converged", outs["rh_hs_converged"]["iterations"])
    rh_conv = per_it("rh_rh_converged", outs["rh_rh_converged"]["iterations"])
    robust_target = 1.0 + v / 2.0
    interval_ratio = outs["rh_rh_converged"]["interval_s"] / outs["rh_hs_converged"]["interval_s"]
    for s in stats.values():
        s.pop("samples_s", None)
    return {
        "compiled_node": compiled.status(), "compiled_in_use": bool(compiled.available()),
        "pinocchio": pin.__version__, "crocoddyl": __import__("crocoddyl").__version__, "repeats": repeats,
        "fixed_iterations": K, "n": hs.horizon, "crocoddyl_problem": croc.facts,
        "hs_ddp": {
            "rh_ddp_per_iteration_s": rh_per, "crocoddyl_per_iteration_s": croc_per, "ratio": rh_per / croc_per,
            "paired_ratio": paired, "target": TARGET, "met": bool(rh_per / croc_per <= TARGET),
            "rh_ddp": {**stats["rh_hs"], **outs["rh_hs"]},
            "crocoddyl": {**stats["crocoddyl"], "iterations": it_c, "cost": cost_c, "warm_start_cost": croc.cost0},
            "crocoddyl_converged": {**stats["crocoddyl_converged"], "iterations": it_cc, "cost": cost_cc,
                                    "per_iteration_s": per_it("crocoddyl_converged", it_cc)},
            "rh_ddp_converged": {**stats["rh_hs_converged"], **outs["rh_hs_converged"],
                                 "per_iteration_s": hs_conv},
        },
        "rh_vs_hs": {
            "vertices": v, "target": robust_target, "rh_per_iteration_s": rh_conv, "hs_per_iteration_s": hs_conv,
            "ratio": rh_conv / hs_conv, "met": bool(rh_conv / hs_conv <= robust_target),
            "interval_ratio": interval_ratio, "interval_met": bool(interval_ratio <= robust_target),
            "rh_ddp": {**stats["rh_rh_converged"], **outs["rh_rh_converged"]},
        },
    }


def format_table(r: dict) -> str:
    h, q = r["hs_ddp"], r["rh_vs_hs"]
    yn = {True: "yes", False: "no"}
    lines = [
        f"two-link walker, paper task, n = {r['n']}; rh-ddp compiled node: {r['compiled_node']}; "
        f"Crocoddyl {r['crocoddyl']}, nthreads = 1; medians of {r['repeats']} interleaved runs",
        "",
        f"HS-DDP per iteration, {r['fixed_iterations']} iterations from zero torques (issue 16: rh-ddp <= "
        f"{h['target']:g} x Crocoddyl)",
        f"{'solver':34s} {'ms/iter':>8s} {'iters':>5s} {'cost':>10s}",
        f"{'rh-ddp HS-DDP (rh_ddp.solve)':34s} {1e3 * h['rh_ddp_per_iteration_s']:8.2f} "
        f"{h['rh_ddp']['iterations']:5d} {h['rh_ddp']['cost']:10.4f}",
        f"{'Crocoddyl SolverDDP (own models)':34s} {1e3 * h['crocoddyl_per_iteration_s']:8.2f} "
        f"{h['crocoddyl']['iterations']:5d} {h['crocoddyl']['cost']:10.4f}",
        f"ratio {h['ratio']:.2f} (paired per round {h['paired_ratio']:.2f}), target {h['target']:g}: met "
        f"{yn[h['met']]}",
        f"to convergence: rh-ddp {1e3 * h['rh_ddp_converged']['per_iteration_s']:.2f} ms/iter over "
        f"{h['rh_ddp_converged']['iterations']} iterations (cost {h['rh_ddp_converged']['cost']:.4f}), Crocoddyl "
        f"{1e3 * h['crocoddyl_converged']['per_iteration_s']:.2f} ms/iter over "
        f"{h['crocoddyl_converged']['iterations']} (cost {h['crocoddyl_converged']['cost']:.4f}; th_stop 1e-9)",
        "(the costs are of different problems: Crocoddyl's impact has no 0.8 factor, see the module docstring)",
        "",
        f"RH-DDP (v = {q['vertices']}) against HS-DDP per iteration, both to convergence (issue 16: <= 1 + v/2 = "
        f"{q['target']:g})",
        f"{'':34s} {'ms/iter':>8s} {'iters':>5s} {'median interval':>16s}",
        f"{'HS-DDP, D = {0}':34s} {1e3 * q['hs_per_iteration_s']:8.2f} "
        f"{h['rh_ddp_converged']['iterations']:5d} {1e3 * h['rh_ddp_converged']['interval_s']:13.2f} ms",
        f"{'RH-DDP, D = [-0.2, 0.2]^2':34s} {1e3 * q['rh_per_iteration_s']:8.2f} "
        f"{q['rh_ddp']['iterations']:5d} {1e3 * q['rh_ddp']['interval_s']:13.2f} ms",
        f"ratio {q['ratio']:.2f} (wall/iterations; between iteration callbacks {q['interval_ratio']:.2f}), "
        f"target {q['target']:g}: met {yn[q['met']]} ({yn[q['interval_met']]})",
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--iterations", type=int, default=None,
                    help="fixed iteration count for both HS-DDP solvers (default: rh-ddp's converged count)")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args(argv)
    results = crocoddyl_walker_benchmark(args.repeats, args.iterations)
    return report(format_table(results), results, args.json)


if __name__ == "__main__":
    raise SystemExit(main())
