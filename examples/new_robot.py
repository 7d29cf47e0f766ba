"""The least you write to plan a robust landing for your own robot with the Python API.

    python examples/new_robot.py [--html landing.html]

Four steps: describe the problem (``legged_problem``), solve it with HS-DDP (D = {0}) and RH-DDP (the box D),
evaluate both policies in closed loop over D (``evaluate``), and animate them (``animate_results``). To use your
robot, change ``URDF``, ``PACKAGE_DIR``, the frame names and the posture; every other line stays.

Here the "own robot" is Solo12's URDF file from example-robot-data, loaded by path as yours would be (no SRDF,
so the standing posture is written out below). The task: drop from 2 cm onto all four feet, with the base's
post-impact vertical velocity uncertain by ±30 %, and come to rest standing. It runs in a few seconds on 2 cores.
The same task as a config file for ``rh-ddp plan`` is ``examples/solo12_landing.toml``.
"""

import argparse
from pathlib import Path

import example_robot_data
import numpy as np
import pinocchio as pin

from rh_ddp import SolverOptions, evaluate, solve
from rh_ddp.legged import (VelocityDisturbance, frame_positions, legged_problem, lift_to_touchdown, load_robot,
                           pd_warm_start, static_torques)

# -- your robot ----------------------------------------------------------------------------------------------------
URDF = example_robot_data.load("solo12").urdf          # the path of your URDF
PACKAGE_DIR = str(Path(URDF).parents[4])               # the folder holding its package (for the meshes)
FEET = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]    # contact frames (point feet)
JOINTS_STANDING = [0.1, 0.8, -1.6, -0.1, 0.8, -1.6, 0.1, -0.8, 1.6, -0.1, -0.8, 1.6]
DT, DROP_STEPS, AFTER_IMPACT_STEPS = 0.01, 6, 30       # impact at step m = 6 (2 cm of free fall), then 0.3 s


def main(html=None):
    robot = load_robot(URDF, floating_base=True)       # adds the free-flyer base; x = [q; v], nq = 19, nv = 18
    model = robot.model

    # Standing on the ground z = 0: base height from the feet's height in the posture (quaternion x, y, z, w).
    q_stand = np.concatenate([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], JOINTS_STANDING])
    q_stand[2] = -frame_positions(model, q_stand, FEET)[:, 2].mean()
    # x0: lifted so that the zero-torque fall (the problem's own Euler step) brings the feet to the ground exactly
    # at step m.
    m = DROP_STEPS
    x0, _ = lift_to_touchdown(model, np.concatenate([q_stand, np.zeros(model.nv)]), FEET, m, 0.0, dt=DT)

    problem = legged_problem(
        robot, contacts_before=[], contacts_after=FEET, impact_frames=FEET,
        # d scales the base's vertical velocity (v[2]) just after the impact by (1 + d), d in [-0.3, 0.3]
        disturbance=VelocityDisturbance([2], "scale"), d_lower=[-0.3], d_upper=[0.3],
        x0=x0, horizon=m + AFTER_IMPACT_STEPS, dt=DT, reset_step=m, ground_height=0.0,
        # costs in the tangent space (ndx = 36): stay near standing, come to rest, hold the standing torques
        x_ref=np.concatenate([q_stand, np.zeros(model.nv)]), u_ref=static_torques(model, q_stand, FEET),
        Q=np.diag([1.0] * 18 + [0.1] * 18), R=1e-2, Qf=np.diag([100.0] * 18 + [10.0] * 18))

    # A warm start matters on a nonlinear robot: zero torque in flight, then a joint PD about the standing
    # torques (an open-loop replay of the standing torques alone buckles the legs).
    us0 = pd_warm_start(model, None, q_stand, static_torques(model, q_stand, FEET), gains=(10.0, 0.3))(problem)

    nominal = problem.nominal()
    hs = solve(nominal, warm_start=us0, options=SolverOptions(max_iter=50))                    # HS-DDP, D = {0}
    rh = solve(problem, warm_start=hs, options=SolverOptions(max_iter=50))  # RH-DDP (the epigraph, as plans), from HS

    ds = problem.disturbance_set.grid(11)       # closed loop over D, the vertices included
    for name, result in (("HS-DDP", hs), ("RH-DDP", rh)):
        ev = evaluate(problem, result.policy, ds)
        print(f"{name}: {result.status.value} in {result.iterations} iterations ({result.solve_time_s:.1f} s), "
              f"worst closed-loop cost {ev.worst_cost:.4f} at d = {ev.worst_d[0]:+.2f}, lowest base height "
              f"{ev.xs[..., 2].min():.3f} m, touchdown held to {result.constraint_violation:.1e} m")

    if html:
        from rh_ddp.viz.meshcat import RobotVisual, animate_results, write_html

        visual = RobotVisual.from_urdf(URDF, package_dirs=[PACKAGE_DIR], root_joint=pin.JointModelFreeFlyer())
        print("animation:", write_html(html, animate_results(problem, {"hs-ddp": hs, "rh-ddp": rh}, visual)))
    return hs, rh


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--html", help="write the animation (both methods, d = 0 and the vertices) to this file")
    main(parser.parse_args().html)
