"""Robot specifications, one module per robot (installed as ``rh_ddp.robots``).

A robot module locates its URDF (in ``rh_ddp.urdf``), builds the Pinocchio model, and provides the continuous
modes (:class:`rh_ddp.problem.DynamicsModel`), the reset maps (:class:`rh_ddp.problem.ResetModel`) with analytic
Jacobians, the leg relabelling and disturbance map, and the default task as a :class:`rh_ddp.problem.HybridProblem`.

- :mod:`rh_ddp.robots.two_link_walker`: the planar compass walker of the paper's section 5.2.
"""
