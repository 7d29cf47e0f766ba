"""Per node, rh-ddp's legged stage models against Crocoddyl's own compiled contact models, in one process:
``python -m benchmarks.crocoddyl_nodes`` (the ``bench`` extra: crocoddyl 3.2.1 beside pin 4.0.0).

Each case is one robot on its contacts at one state off the plan (joints and velocities perturbed; Solo12's and
TALOS's feet displaced from their anchors, so that the Baumgarte position term acts; the walker's foot on its
anchor, where the two models agree, see ``_cases``):

- rh-ddp: :class:`rh_ddp.legged.ContactDynamics` ``step`` (one explicit step of the constrained dynamics) and
  ``step`` + ``jacobians`` (its derivatives in the state's tangent space and the control);
- Crocoddyl: ``IntegratedActionModelEuler(DifferentialActionModelContactFwdDynamics(...))`` with the same contacts
  (``ContactModel2D`` for the walker's planar foot, ``ContactModel3D`` for point feet, ``ContactModel6D`` for
  soles), the same Baumgarte gains and a state and a control residual cost, as issue 16 measured it: ``calc``, and
  ``calc`` + ``calcDiff``.

Both are timed as the fastest of repeated batches (on a shared machine the minimum is what the code costs), and
the ratio rh-ddp / Crocoddyl is printed against issue 16's target of 1.5. ``|Δa|`` is the largest difference of
the two models' accelerations at that state and control: that they model the same constrained dynamics.

They are not quite the same problem, and the table says where not: Crocoddyl integrates semi-implicitly (v first,
then q with the new v) where rh-ddp steps explicitly; its nodes include their costs, rh-ddp's dynamics do not
(rh-ddp's quadratic costs are a few µs more); and the walker's actuation in Crocoddyl is the full one (its four
joints, the two sliders of the hip too), where rh-ddp selects the two hip joints.
"""

from __future__ import annotations

import argparse

import numpy as np
import pinocchio as pin

from .contact_nodes import _per_call_us  # the same timing: the fastest of repeated batches
from .report import report

TARGET = 1.5


def _crocoddyl_node(model, frames, anchors, kind: str, actuation: str, omega: float, dt: float, nu_rh: int):
    """Crocoddyl's integrated contact node for ``model`` on ``frames`` anchored at ``anchors``."""
    import crocoddyl

    state = crocoddyl.StateMultibody(model)
    act = crocoddyl.ActuationModelFull(state) if actuation == "full" else crocoddyl.ActuationModelFloatingBase(state)
    nu = act.nu
    contacts = crocoddyl.ContactModelMultiple(state, nu)
    gains = np.array([omega ** 2, 2.0 * omega])
    for name, anchor in zip(frames, anchors):
        fid = model.getFrameId(name)
        if kind == "planar_xz":
            contact = crocoddyl.ContactModel2D(state, fid, np.asarray(anchor, dtype=float), nu, gains)
        elif kind == "3d":
            contact = crocoddyl.ContactModel3D(state, fid, np.asarray(anchor, dtype=float),
                                               pin.ReferenceFrame.LOCAL_WORLD_ALIGNED, nu, gains)
        else:
            contact = crocoddyl.ContactModel6D(state, fid, anchor, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED, nu, gains)
        contacts.addContact(name, contact)
    costs = crocoddyl.CostModelSum(state, nu)
    costs.addCost("state", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelState(state, state.zero(), nu)),
                  1e-2)
    costs.addCost("control", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControl(state, nu)), 1e-3)
    dam = crocoddyl.DifferentialActionModelContactFwdDynamics(state, act, contacts, costs, 0.0, True)
    iam = crocoddyl.IntegratedActionModelEuler(dam, dt)
    return iam, iam.createData(), nu


def _cases():
    """(name, rh-ddp mode, x, u, Crocoddyl spec, how they differ)."""
    from rh_ddp import legged
    from rh_ddp.robots import two_link_walker as walker

    rng = np.random.default_rng(0)
    x = np.array([0.5795, 0.9833, 0.1832, 0.3687, 0.8365, -0.1556, 0.8508, 0.7784])
    # the foot on its anchor: Crocoddyl's 2-D contact takes the Baumgarte position error in the foot's local axes,
    # rh-ddp in the world's, so off the anchor the two models differ (0.74 in v̇ at 1 cm); on it they agree
    anchor = walker.foot_positions(x)[0]
    mode = walker.stance_mode(anchor)
    yield ("two-link walker, stance foot (planar x-z)", mode, x, np.array([1.0, -0.5]),
           dict(model=walker.robot().model, frames=[walker.STANCE_FOOT], anchors=[anchor], kind="planar_xz",
                actuation="full", omega=walker.BAUMGARTE_OMEGA, dt=walker.DT),
           "Crocoddyl actuates all 4 joints")
    for name, frames, kind, posture in (
            ("solo12", ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"], "3d", "standing"),
            ("talos_legs", ["left_sole_link", "right_sole_link"], "6d", "half_sitting")):
        robot = legged.load_robot(name)
        model, q0 = robot.model, robot.reference(posture)
        x0 = np.concatenate([q0, np.zeros(model.nv)])
        omega, dt = 20.0, 0.01
        mode = legged.ContactDynamics.anchored_at(model, frames, x0, dt=dt, contact_type=kind, baumgarte_omega=omega)
        data = model.createData()
        pin.framesForwardKinematics(model, data, q0)
        placements = [data.oMf[model.getFrameId(f)].copy() for f in frames]
        anchors = [p.translation.copy() for p in placements] if kind == "3d" else placements
        q = pin.integrate(model, q0, 0.05 * rng.standard_normal(model.nv))
        xs = np.concatenate([q, 0.3 * rng.standard_normal(model.nv)])
        yield (f"{name}, {len(frames)} feet ({kind})", mode, xs, rng.standard_normal(mode.nu),
               dict(model=model, frames=frames, anchors=anchors, kind=kind, actuation="floating", omega=omega, dt=dt),
               "")


def crocoddyl_node_benchmark(batch: int = 200, repeats: int = 15) -> dict:
    out = {}
    for name, mode, x, u, spec, differs in _cases():
        iam, data, nu = _crocoddyl_node(nu_rh=mode.nu, **spec)
        u_c = np.zeros(nu)
        u_c[nu - mode.nu:] = u  # the walker's full actuation: the sliders unactuated (zero) first
        rh_step = _per_call_us(lambda: mode.step(x, u), batch, repeats)
        rh_both = _per_call_us(lambda: (mode.step(x, u), mode.jacobians(x, u)), batch, repeats)
        cr_calc = _per_call_us(lambda: iam.calc(data, x, u_c), batch, repeats)
        cr_both = _per_call_us(lambda: (iam.calc(data, x, u_c), iam.calcDiff(data, x, u_c)), batch, repeats)
        # the same dynamics? both models' accelerations at (x, u) (rh-ddp's selection of the walker's hip joints is
        # Crocoddyl's full actuation with the sliders' torques zero)
        iam.calc(data, x, u_c)
        q, v = x[:spec["model"].nq], x[spec["model"].nq:]
        accel_gap = float(np.max(np.abs(mode.acceleration(q, v, u)[0] - data.differential.xout)))
        out[name] = {"acceleration_gap": accel_gap, "rh_step_us": rh_step, "rh_step_jacobians_us": rh_both, "crocoddyl_calc_us": cr_calc,
                     "crocoddyl_calc_calcdiff_us": cr_both, "step_ratio": rh_step / cr_calc,
                     "derivatives_ratio": rh_both / cr_both, "differs": differs}
    return out


def format_table(results: dict) -> str:
    head = (f"{'robot, contacts':44s} {'rh step':>9s} {'croc calc':>9s} {'ratio':>6s}   {'rh +jac':>9s} "
            f"{'croc +diff':>10s} {'ratio':>6s}  {'|Δa|':>7s}  met (<= {TARGET:g})")
    lines = [head, "-" * len(head)]
    for name, r in results.items():
        met = "yes" if max(r["step_ratio"], r["derivatives_ratio"]) <= TARGET else "no"
        lines.append(f"{name:44s} {r['rh_step_us']:7.1f}µs {r['crocoddyl_calc_us']:7.1f}µs {r['step_ratio']:6.2f}   "
                     f"{r['rh_step_jacobians_us']:7.1f}µs {r['crocoddyl_calc_calcdiff_us']:8.1f}µs "
                     f"{r['derivatives_ratio']:6.2f}  {r['acceleration_gap']:7.1e}  {met}"
                     + (f"  ({r['differs']})" if r["differs"] else ""))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args(argv)
    results = crocoddyl_node_benchmark(args.batch, args.repeats)
    from rh_ddp import compiled

    # which path the rh step columns are
    return report(f"rh-ddp: {compiled.status()}; Pinocchio {pin.__version__}\n{format_table(results)}", results,
                  args.json)


if __name__ == "__main__":
    raise SystemExit(main())
