"""The solvers, one file each, over a shared base:

- :mod:`rh_ddp.solvers.options` — :class:`SolverOptions`, one type for both solvers, whose algorithm choice
  (``robust_model``) is explicit and checked in one place, with one default per option;
- :mod:`rh_ddp.solvers.base` — what every solver shares: options (re-exported), statuses, one iteration's record,
  the result (built by keyword), the accepted iterate, the line search of eq. (25), the Levenberg–Marquardt
  regularisation and the augmented-Lagrangian outer loop, written once;
- :mod:`rh_ddp.solvers.lse` — the paper's RH-DDP with its log-sum-exp reset model (:class:`DDPSolver`);
- :mod:`rh_ddp.solvers.epigraph` — the minimax over the scenario tree in epigraph form (:class:`ScenarioTreeSolver`);
- :mod:`rh_ddp.solvers.simplex_qp` — the QP over the simplex of the epigraph step (and of the adaptive policy);
- :mod:`rh_ddp.solvers.entry` — :func:`solve`, which chooses between them.

Each solver matches on node kinds in one place (its ``node_steps``). The package imports none of its modules here,
so that importing one of them (the adaptive policy imports the QP) loads no solver.
"""
