"""The two-link walker (paper §5.2, ``make_walker_problem("paper", robust=False)``): HS-DDP per iteration.

The Crocoddyl peer solves the *same discrete problem*: rh-ddp's own walker models (stance KKT dynamics with
Baumgarte terms, explicit Euler; the impact with relabelling at d = 0; the quadratic costs) wrapped as Python
``crocoddyl.ActionModelAbstract`` nodes, solved by ``crocoddyl.SolverDDP`` from the same warm start (zero torques).
The solutions must agree (cost to 1e-6 relative: the two solvers' line searches and regularisation differ, the
optimum does not). Both sides pay the same Python/Pinocchio model evaluations, so the ratio compares the solvers
around them.

Not here: Crocoddyl's own C++ contact dynamics (``DifferentialActionModelContactFwdDynamics`` + ``ContactModel2D``,
``ActionModelImpulseFwdDynamics``). In this environment libcrocoddyl 3.2.1 is loaded against libpinocchio 4.1
(the ``pin`` wheel rh-ddp needs), and its multibody models are broken by that ABI mismatch: the contact Jacobian
comes back as zeros and ``calcDiff`` segfaults. (It would also not be the same discrete problem: Crocoddyl's Euler
is semi-implicit, and its C++ actuation models cannot select the two leg joints.)
"""

from __future__ import annotations

import numpy as np

from rh_ddp import SolverOptions, solve

from .timing import interleaved_medians


def _wrapped_models(problem):
    """Crocoddyl Python action models for every node of an rh-ddp problem at d = 0 (the same discrete problem)."""
    import crocoddyl

    nx, nu, n = problem.nx, problem.nu, problem.horizon
    rc, tc = problem.nodes[0].cost, problem.terminal_cost
    state = crocoddyl.StateVector(nx)

    class Stage(crocoddyl.ActionModelAbstract):
        def __init__(self, dynamics):
            crocoddyl.ActionModelAbstract.__init__(self, state, nu, 0)
            self.dynamics = dynamics

        def calc(self, data, x, u=None):
            data.xnext[:] = self.dynamics.step(x, u)
            data.cost = float(rc.value(x, u))

        def calcDiff(self, data, x, u=None):
            data.Fx[:, :], data.Fu[:, :] = self.dynamics.jacobians(x, u)
            l_x, l_u, l_xx, l_uu, l_ux = rc.derivatives(x[None], u[None])
            data.Lx[:], data.Lu[:], data.Lxx[:, :], data.Luu[:, :] = l_x[0], l_u[0], l_xx[0], l_uu[0]
            data.Lxu[:, :] = l_ux[0].T

    class Reset(crocoddyl.ActionModelAbstract):
        """x' = P(x; 0), no input, no stage cost (eq. 2 drops it at k = m)."""

        def __init__(self, reset, nd):
            crocoddyl.ActionModelAbstract.__init__(self, state, nu, 0)
            self.reset, self.d = reset, np.zeros(nd)

        def calc(self, data, x, u=None):
            data.xnext[:] = self.reset.apply(x, self.d)
            data.cost = 0.0

        def calcDiff(self, data, x, u=None):
            data.Fx[:, :] = self.reset.jacobians(x, self.d)[0]
            data.Fu[:, :] = 0.0

    class Terminal(crocoddyl.ActionModelAbstract):
        def __init__(self):
            crocoddyl.ActionModelAbstract.__init__(self, state, nu, 0)

        def calc(self, data, x, u=None):
            data.cost = float(tc.value(x))

        def calcDiff(self, data, x, u=None):
            data.Lx[:], data.Lxx[:, :] = tc.derivatives(x)

    stages = {}
    models = []
    for k, node in enumerate(problem.nodes):
        if not node.has_control:
            models.append(Reset(node.reset, node.reset.nd))
        else:
            mode = problem.nodes[k].dynamics
            stages.setdefault(id(mode), Stage(mode))
            models.append(stages[id(mode)])
    return models, Terminal()


class _Croc:
    def __init__(self, x0, models, terminal, nu, max_iter):
        import crocoddyl

        self.problem = crocoddyl.ShootingProblem(np.asarray(x0, float), models, terminal)
        self.problem.nthreads = 1  # Python nodes hold the GIL; one thread is Crocoddyl's fastest here
        self.solver = crocoddyl.SolverDDP(self.problem)
        self.solver.th_stop = 1e-9
        self.us0 = [np.zeros(nu)] * self.problem.T
        self.xs0 = self.problem.rollout(self.us0)
        self.max_iter = max_iter

    def solve(self):
        self.solver.solve(self.xs0, self.us0, self.max_iter, True)
        return int(self.solver.iter), float(self.solver.cost)


def walker_benchmark(repeats: int = 5) -> dict:
    from rh_ddp.robots import two_link_walker as walker

    problem = walker.make_walker_problem("paper", robust=False)
    nu = problem.nu
    ours = solve(problem)
    if not ours.converged:
        raise RuntimeError(f"rh-ddp's HS-DDP on the walker did not converge: {ours.message}")
    same = _Croc(problem.x0, *_wrapped_models(problem), nu, 200)
    it_same, cost_same = same.solve()
    rel = abs(cost_same - ours.worst_cost) / abs(ours.worst_cost)
    if not rel <= 1e-6:
        raise AssertionError(f"walker: rh-ddp cost {ours.worst_cost!r} and Crocoddyl's on the same models "
                             f"{cost_same!r} differ by {rel:.2e} (relative)")
    stats, outs = interleaved_medians({
        "rh_ddp": lambda: solve(problem),
        "crocoddyl_same_models": same.solve,
    }, repeats)
    it_ours = outs["rh_ddp"].iterations
    it_same, _ = outs["crocoddyl_same_models"]
    per = {
        "rh_ddp": stats["rh_ddp"]["median_s"] / it_ours,
        "same": stats["crocoddyl_same_models"]["median_s"] / max(it_same, 1),
    }
    # rh-ddp's own split: the time in the walker model's Python/Pinocchio calls against the solver proper.
    from rh_ddp.solver import DDPSolver
    import time
    xs, us = ours.xs, ours.us
    bp = DDPSolver(problem, SolverOptions())
    bp.alpha, bp.mu = 1e4, 1e-9
    D = bp.vertices
    t = time.perf_counter()
    derivatives = bp.compute_derivatives(xs, us, D[0])
    t_jac = time.perf_counter() - t
    t = time.perf_counter()
    bp.backward_pass(xs, us, 0, derivatives)
    t_bp = time.perf_counter() - t + t_jac
    return {
        "status": "ok", "n": problem.horizon, "nx": problem.nx, "nu": nu,
        "rh_ddp": {**stats["rh_ddp"], "iterations": it_ours, "cost": ours.worst_cost},
        "crocoddyl_same_models": {**stats["crocoddyl_same_models"], "iterations": it_same, "cost": cost_same,
                                  "cost_rel_diff": rel},
        "crocoddyl_native": "not run: libcrocoddyl 3.2.1 against libpinocchio 4.1 (zero contact Jacobians, "
                            "segfault in calcDiff)",
        "rh_ddp_per_iteration_s": per["rh_ddp"],
        "crocoddyl_per_iteration_s": per["same"],
        "ratio": per["rh_ddp"] / per["same"],
        "rh_ddp_backward_pass_s": t_bp,          # one backward pass, including the walker Jacobians ...
        "rh_ddp_walker_jacobians_s": t_jac,      # ... which alone take this long (Python + Pinocchio, 300 steps)
    }
