"""The same shooting problems in Crocoddyl, built from an rh-ddp problem.

A linear-quadratic hybrid problem (``LinearDynamics`` modes, an ``AffineReset``, the quadratic costs) at the
nominal disturbance d = 0 becomes a ``crocoddyl.ShootingProblem`` of ``ActionModelLQR`` nodes:

- running node k (k ≠ m): x' = F x + G u + c with cost ½x'(2Q)x + ½u'(2R)u + q'x + r'u, q = −2Q x_ref,
  r = −2R u_ref. rh-ddp's costs have no ½ (the paper's convention), Crocoddyl's have one: hence the factors 2.
- the reset node k = m: x' = P x + c_reset (+ E·0), B = 0 (the reset takes no input), zero cost: eq. (2) drops
  the stage cost at k = m.
- the terminal node: Crocoddyl's terminal LQR cost is ½x'(2Q_f)x + q_f'x, q_f = −2Q_f x_ref.

Crocoddyl drops the constants x_ref'Q x_ref (and the like); :func:`cost_offset` returns them so that costs compare.
"""

from __future__ import annotations

import numpy as np


def _lqr(crocoddyl, A, B, Q, R, f, q, r):
    nx, nu = B.shape
    return crocoddyl.ActionModelLQR(np.asarray(A, float), np.asarray(B, float), np.asarray(Q, float),
                                    np.asarray(R, float), np.zeros((nx, nu)), np.asarray(f, float),
                                    np.asarray(q, float), np.asarray(r, float))


def lq_shooting_problem(problem):
    """A ``crocoddyl.ShootingProblem`` for an rh-ddp linear-quadratic hybrid problem at d = 0."""
    import crocoddyl

    nx, nu, n = problem.nx, problem.nu, problem.horizon
    rc, tc = problem.nodes[0].cost, problem.terminal_cost
    Q2, R2 = 2.0 * rc.Q, 2.0 * rc.R
    q, r = -Q2 @ rc.x_ref, -R2 @ rc.u_ref
    cache = {}
    models = []
    for k, node in enumerate(problem.nodes):
        if not node.has_control:
            ev = node
            models.append(_lqr(crocoddyl, ev.reset.P, np.zeros((nx, nu)), np.zeros((nx, nx)), np.zeros((nu, nu)),
                               ev.reset.c + ev.reset.E @ np.zeros(ev.reset.nd), np.zeros(nx), np.zeros(nu)))
            continue
        mode = problem.nodes[k].dynamics
        if id(mode) not in cache:  # one action model per mode, shared by its nodes (as Crocoddyl users do)
            cache[id(mode)] = _lqr(crocoddyl, mode.F, mode.G, Q2, R2, mode.c, q, r)
        models.append(cache[id(mode)])
    Qf2 = 2.0 * tc.Qf
    terminal = _lqr(crocoddyl, np.eye(nx), np.zeros((nx, nu)), Qf2, np.zeros((nu, nu)), np.zeros(nx),
                    -Qf2 @ tc.x_ref, np.zeros(nu))
    return crocoddyl.ShootingProblem(np.asarray(problem.x0, float), models, terminal)


def cost_offset(problem) -> float:
    """rh-ddp's eq. (2) minus Crocoddyl's cost of the same trajectory: the constants Crocoddyl's LQR omits."""
    rc, tc = problem.nodes[0].cost, problem.terminal_cost
    stages = problem.horizon - len(problem.reset_steps)
    return float(stages * (rc.x_ref @ rc.Q @ rc.x_ref + rc.u_ref @ rc.R @ rc.u_ref) + tc.x_ref @ tc.Qf @ tc.x_ref)


class CrocoddylDDP:
    """Crocoddyl's SolverDDP on a shooting problem, started like rh-ddp: from the rollout of zero controls.

    ``nthreads``: Crocoddyl's OpenMP threads for calc/calcDiff (None: its default). On a loaded 2-core machine
    its default of 2 threads can be 10x slower than 1 (threads wait for a core), so the runner times both and
    compares with the faster.
    """

    def __init__(self, shooting_problem, max_iter: int = 200, nthreads: int | None = None):
        import crocoddyl

        self.problem = shooting_problem
        if nthreads is not None:
            shooting_problem.nthreads = nthreads
        self.nthreads = shooting_problem.nthreads
        self.solver = crocoddyl.SolverDDP(shooting_problem)
        self.solver.th_stop = 1e-9
        self.max_iter = max_iter
        nu = shooting_problem.runningModels[0].nu
        self.us0 = [np.zeros(nu)] * shooting_problem.T
        self.xs0 = shooting_problem.rollout(self.us0)

    def solve(self):
        self.solver.solve(self.xs0, self.us0, self.max_iter, True)
        return self.solver

    @property
    def cost(self) -> float:
        return float(self.solver.cost)

    @property
    def iterations(self) -> int:
        return int(self.solver.iter)
