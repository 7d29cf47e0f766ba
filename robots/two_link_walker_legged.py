r"""The two-link walker of :mod:`rh_ddp.robots.two_link_walker`, rebuilt on the general legged API.

Same URDF (``rh_ddp.urdf/two_link_walker.urdf``, fixed base: hip_x, hip_z prismatic, then the two leg joints),
same x0, horizon, Δt, costs, modes and disturbance, but every model comes from :func:`rh_ddp.legged.legged_problem`:

- contacts: ``contact_type="planar_xz"`` (rows x and z of the point contact, world axes): the stance foot before
  the impact, the swing foot at it, the new stance foot (the old swing foot, after the relabelling) after it;
- modes: :class:`~rh_ddp.legged.ContactDynamics` with Baumgarte ω_b = 20 rad/s, anchored at the stance foot in
  x0 (k < m) and, in the paper scenario (m = 1), at the touchdown point q0 + Δt v0 (k > m); velocity-level
  (``anchors=None``) after the impact in the swing scenario;
- reset: :class:`~rh_ddp.legged.ImpactReset` onto the swing foot, the leg relabelling
  R = blkdiag(I₂, [[1, −1], [0, −1]]) on q and v through the ``relabel`` hook, then
  :class:`~rh_ddp.legged.VelocityDisturbance` scaling v_x by (0.8 + d1) and θ̇2 by (0.8 + d2), and the "keep"
  projection onto the new stance foot: with [J_st; K] square it re-solves (v_z, θ̇1) from J_st v⁺ = 0 with
  (v_x, θ̇2) held, exactly the hand-written walker's map;
- costs: :class:`~rh_ddp.legged.ManifoldRunningCost` with Q = 0, R = r I and
  :class:`~rh_ddp.legged.ManifoldTerminalCost` with the walker's Q_f about x_ref = (·, l, 0, …) (the walker's
  configuration space is Euclidean, so x ⊖ x_ref = x − x_ref and the costs are the walker's quadratic ones);
- swing scenario: the touchdown condition is :class:`~rh_ddp.legged.ContactHeightConstraint` on the swing foot at
  x_m (``legged_problem``'s default for m ≥ 2), the walker's ``SwingFootHeight``.
"""

from __future__ import annotations

import numpy as np

from rh_ddp.legged import PLANAR_XZ, Relabelling, VelocityDisturbance, legged_problem
from rh_ddp.robots import two_link_walker as walker

#: The walker's relabelling on the whole state [q; v] (R on both; the state is Euclidean, so its Jacobian is it).
STATE_RELABEL = np.kron(np.eye(2), walker.RELABEL)


def walker_relabelling() -> Relabelling:
    """x ↦ blkdiag(R, R) x, the legs' roles swapped."""
    return Relabelling(apply=lambda x: STATE_RELABEL @ np.asarray(x, dtype=float),
                       jacobian=lambda x: STATE_RELABEL.copy())


def walker_disturbance(nominal_factor: float = walker.NOMINAL_VELOCITY_FACTOR) -> VelocityDisturbance:
    """d1 scales v_x (coordinate 0), d2 scales θ̇2 (coordinate 3), each about ``nominal_factor``."""
    return VelocityDisturbance(coordinates=[0, 3], kinds="scale", nominal=nominal_factor)


def make_walker_problem_via_legged(scenario: str = "paper", robust: bool = True, *, horizon: int | None = None,
                                   weights: dict | None = None, d_bound: float = walker.PAPER_D_BOUND, x0=None,
                                   reset_step: int | None = None):
    """:func:`rh_ddp.robots.two_link_walker.make_walker_problem` built through :func:`rh_ddp.legged.legged_problem`
    (same arguments and defaults)."""
    if scenario not in walker.WALKER_SCENARIOS:
        raise ValueError(f"unknown walker scenario {scenario!r}; known: "
                         f"{', '.join(map(repr, walker.WALKER_SCENARIOS))}.")
    if scenario == "paper" and reset_step not in (None, 1):
        raise ValueError(f"the paper scenario has its impact at m = 1, got reset_step = {reset_step}.")
    w = dict(walker.PAPER_WEIGHTS)
    if weights:
        unknown = sorted(set(weights) - set(w))
        if unknown:
            raise ValueError(f"unknown walker weight(s) {unknown}; known: {sorted(w)}.")
        w.update(weights)
    if scenario == "paper":
        m = 1
        x0 = walker.natural_step_x0().x0 if x0 is None else np.asarray(x0, dtype=float)
        horizon = walker.PAPER_HORIZON if horizon is None else horizon
    else:
        m = walker.SWING_RESET_STEP if reset_step is None else reset_step
        if int(m) != m or m < 2:
            raise ValueError(f"the swing scenario's impact step m must be an integer >= 2, got {m}.")
        m = int(m)
        x0 = walker.swing_x0(m).x0 if x0 is None else np.asarray(x0, dtype=float)
        horizon = m + walker.SWING_POST_IMPACT_STEPS if horizon is None else horizon
    x_ref = np.zeros(walker.NX)
    x_ref[1] = walker.LEG_LENGTH
    return legged_problem(
        walker.default_urdf_path(),
        contacts_before=[walker.STANCE_FOOT],
        contacts_after=[walker.SWING_FOOT],
        impact_frames=[walker.SWING_FOOT],
        contacts_after_relabel=[walker.STANCE_FOOT],
        relabel=walker_relabelling(),
        disturbance=walker_disturbance(),
        projection="keep",
        d_lower=[-d_bound] * walker.ND, d_upper=[d_bound] * walker.ND, robust=robust,
        x0=x0, horizon=horizon, dt=walker.DT, reset_step=m,
        Q=np.zeros((walker.NX, walker.NX)), R=w["torque"] * np.eye(walker.NU),
        Qf=walker.terminal_weight_matrix(w), x_ref=x_ref,
        anchors_before="x0", anchors_after=None,  # m = 1: the touchdown point; m >= 2: velocity-level
        touchdown_constraint=scenario == "swing",
        baumgarte_omega=walker.BAUMGARTE_OMEGA, actuation=walker.B_INPUT, floating_base=False,
        contact_type=PLANAR_XZ,
    )
