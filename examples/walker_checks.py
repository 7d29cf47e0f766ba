"""Print the two-link walker's physics and derivative checks (the numbers quoted in the README).

    python examples/walker_checks.py

The same quantities are asserted, with thresholds, by tests/test_walker_model.py; this script prints their values for
the walker's models (rh_ddp.legged's planar contacts): analytic Jacobians against central differences, stance-foot
drift with and without Baumgarte stabilisation, and what the rigid impact does to energy, angular momentum and the
new stance foot at the task's x0.
"""

import numpy as np

from rh_ddp.numdiff import NumDiffDynamics, NumDiffReset
from rh_ddp.robots import two_link_walker as walker


def relative_error(A, A_fd):
    return float(np.linalg.norm(A - A_fd) / max(np.linalg.norm(A_fd), 1.0))


def random_state(rng):
    q = np.array([rng.uniform(-1.0, 1.0), rng.uniform(0.7, 1.1), rng.uniform(-0.6, 0.6), rng.uniform(-1.2, 1.2)])
    return np.concatenate([q, rng.normal(size=4)])


def stance_drift(dynamics, x, steps, rng):
    """Largest stance-foot distance from its anchor over a stance under a posture PD plus random torques."""
    noise = rng.normal(scale=5.0, size=(steps, 2))
    worst = 0.0
    for k in range(steps):
        u = np.array([-300.0 * (x[2] - 0.1) - 60.0 * x[6], -100.0 * (x[3] + 0.3) - 20.0 * x[7]]) + noise[k]
        x = dynamics.step(x, u)
        worst = max(worst, float(np.linalg.norm(walker.foot_positions(x)[0] - dynamics.anchors[0])))
    return worst


def main():
    rng = np.random.default_rng(0)
    stance, impact = walker.stance_mode(anchor=(0.03, -0.01)), walker.impact_reset()
    errors = {"f_x": 0.0, "f_u": 0.0, "P_x": 0.0, "P_d": 0.0}
    for _ in range(10):
        x, u, d = random_state(rng), rng.normal(scale=5.0, size=2), rng.uniform(-0.2, 0.2, size=2)
        for name, a, b in zip(("f_x", "f_u"), stance.jacobians(x, u), NumDiffDynamics(stance).jacobians(x, u)):
            errors[name] = max(errors[name], relative_error(a, b))
        for name, a, b in zip(("P_x", "P_d"), impact.jacobians(x, d), NumDiffReset(impact).jacobians(x, d)):
            errors[name] = max(errors[name], relative_error(a, b))
    print("analytic Jacobians vs central differences (h = 1e-6), worst relative error over 10 random states:")
    for name, e in errors.items():
        print(f"  {name}: {e:.1e}")

    x_minus = np.array([np.sin(0.25), np.cos(0.25), 0.25, 0.5, 1.2 * np.cos(0.25), -1.2 * np.sin(0.25), 1.2, 0.3])
    x_plus = impact.apply(x_minus, np.zeros(2))
    steps = int(round(1.5 / walker.DT))
    with_b = stance_drift(walker.stance_mode_for(x_plus), x_plus, steps, np.random.default_rng(14))
    without = stance_drift(walker.stance_mode_for(x_plus, baumgarte_omega=0.0), x_plus, steps,
                           np.random.default_rng(14))
    print(f"stance-foot drift over 1.5 s: {1e3 * with_b:.2f} mm with Baumgarte, {1e3 * without:.2f} mm without")

    x0 = walker.natural_step_x0().x0
    x1 = walker.make_walker_problem().modes[0].step(x0, np.zeros(2))  # the pre-impact state x_m at m = 1
    q, v = x1[:4], x1[4:]
    v_hat = impact.impact_velocity(q, v)
    x_hat = np.concatenate([q, v_hat])
    print(f"x0 = {np.array2string(x0, precision=4)}")
    print(f"kinetic energy through the impact at the task's x_m: {walker.kinetic_energy(x1):.3f} J -> "
          f"{walker.kinetic_energy(x_hat):.3f} J (rigid impact), {walker.kinetic_energy(impact.apply(x1, np.zeros(2))):.3f} J "
          f"after the 0.8 factor at d = 0")
    point = walker.foot_positions(x1)[1]
    dL = abs(walker.angular_momentum_about(x_hat, point) - walker.angular_momentum_about(x1, point))
    print(f"angular momentum about the impacting foot: change {dL:.1e}")
    worst_v = max(np.abs(walker.foot_velocities(impact.apply(x1, d))[0]).max()
                  for d in [(-0.2, -0.2), (-0.2, 0.2), (0.2, -0.2), (0.2, 0.2), (0.0, 0.0)])
    print(f"new stance foot speed after the disturbed reset, worst over the vertices and 0: {worst_v:.1e} m/s")


if __name__ == "__main__":
    main()
