"""The MuJoCo model of a plan's robot against Pinocchio's (rh_ddp.sim.model, rh_ddp.sim.joint_map)."""

import numpy as np
import pytest

pytest.importorskip("mujoco")

from rh_ddp.config import load_config  # noqa: E402
from rh_ddp.sim.model import (SimModelError, build_sim_model, check_against_pinocchio, ground_height_of,  # noqa: E402
                              random_states, robot_urdf)


def _sim(path):
    config = load_config(path)
    problem = config.problem
    pin_model = next(seg.node.dynamics.model for seg in problem.segments if seg.node.has_control)
    return build_sim_model(problem, pin_model, robot_urdf(config.text, config.base_dir),
                           ground_height=ground_height_of(problem, config.text), friction=config.friction,
                           dt=config.dt)


@pytest.fixture(scope="module")
def solo():
    return _sim("examples/solo12_landing.toml")


def test_solo12_matches_pinocchio(solo):
    diffs = check_against_pinocchio(solo, samples=4, tol=1e-10)
    assert set(diffs) == {"mass", "com", "mass_matrix", "frames", "frame_velocities", "acceleration"}
    assert solo.mj_model.opt.timestep <= 5e-4 and solo.substeps * solo.mj_model.opt.timestep == pytest.approx(solo.dt)
    assert solo.mj_model.nu == 12 and solo.frames == ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]


def test_walker_planar_joints_match():
    sim = _sim("examples/two_link_walker.toml")
    check_against_pinocchio(sim, samples=4, tol=1e-10)
    assert sim.mj_model.nq == sim.mj_model.nv == 4  # slide x, slide z, two hinges: no free joint


def test_state_round_trip_and_base_velocity_frame(solo):
    x = random_states(solo.pin_model, 1, seed=3)[0]
    qpos, qvel = solo.joint_map.to_mujoco(x)
    np.testing.assert_allclose(solo.joint_map.from_mujoco(qpos, qvel), x, atol=1e-14)
    # MuJoCo's quaternion is (w, x, y, z), Pinocchio's (x, y, z, w)
    np.testing.assert_allclose(qpos[3:7], [x[6], x[3], x[4], x[5]])
    # MuJoCo's free-joint linear velocity is in the world frame, Pinocchio's in the base frame
    import pinocchio as pin
    R = pin.Quaternion(x[6], x[3], x[4], x[5]).toRotationMatrix()
    nq = solo.pin_model.nq
    np.testing.assert_allclose(qvel[:3], R @ x[nq:nq + 3], atol=1e-14)
    np.testing.assert_allclose(qvel[3:6], x[nq + 3:nq + 6], atol=1e-14)


def test_a_wrong_joint_map_is_caught(solo):
    wrong = solo.joint_map.swapped("FL_KFE", "HR_KFE")
    with pytest.raises(SimModelError, match="does not match the Pinocchio model"):
        check_against_pinocchio(solo, samples=2, joint_map=wrong)


def test_a_wrong_quaternion_order_or_velocity_frame_is_caught(solo):
    from rh_ddp.sim.joint_map import JointMap

    class XyzwQuaternion(JointMap):
        def to_mujoco(self, x):
            qpos, qvel = super().to_mujoco(x)
            qpos[3:7] = x[3:7]  # Pinocchio's (x, y, z, w) copied as if it were MuJoCo's (w, x, y, z)
            return qpos, qvel

    class LocalLinearVelocity(JointMap):
        def to_mujoco(self, x):
            qpos, qvel = super().to_mujoco(x)
            qvel[:3] = x[self.nq:self.nq + 3]  # the base-frame velocity taken for a world-frame one
            return qpos, qvel

    for wrong in (XyzwQuaternion, LocalLinearVelocity):
        with pytest.raises(SimModelError, match="does not match"):
            check_against_pinocchio(solo, samples=2, joint_map=wrong(solo.pin_model, solo.mj_model))


def _walker_with_hip_inertia(tmp_path, inertia: str):
    """The walker's config on a copy of its URDF whose hip (a moving link: it slides) has ``inertia``."""
    import re
    from pathlib import Path

    from rh_ddp.config.build import shipped_urdf

    urdf = Path(shipped_urdf("two_link_walker")).read_text()
    urdf = re.sub(r'(<link name="hip">.*?)<inertia [^>]*/>', lambda m: m.group(1) + inertia, urdf, count=1, flags=re.S)
    (tmp_path / "walker.urdf").write_text(urdf)
    text = Path("examples/two_link_walker.toml").read_text().replace(
        'name = "two_link_walker"', 'urdf = "walker.urdf"\nfloating_base = false', 1)
    (tmp_path / "walker.toml").write_text(text)
    return tmp_path / "walker.toml"


def test_a_point_mass_link_written_with_rounding_below_zero_is_a_point_mass(tmp_path):
    """iCub's URDF (example-robot-data's icub_reduced) gives links a mass and a rotational inertia of -5.4e-20 kg m²:
    Pinocchio takes it, and building the MuJoCo model raised Pinocchio's "The 3d inertia should be positive" from
    the CLI as a traceback. Now rounding below zero is zero, and the model matches Pinocchio's."""
    path = _walker_with_hip_inertia(
        tmp_path, '<inertia ixx="-5.42101e-20" ixy="0" ixz="0" iyy="-5.42101e-20" iyz="0" izz="0"/>')
    sim = _sim(path)
    check_against_pinocchio(sim, samples=4, tol=1e-10)


def test_a_link_inertia_that_is_not_positive_semi_definite_is_refused_naming_the_link(tmp_path):
    """The plan's loader refuses such a URDF; the MuJoCo side too, for a URDF changed after the plan was made."""
    path = _walker_with_hip_inertia(tmp_path, '<inertia ixx="0.04" ixy="0" ixz="0" iyy="0.04" iyz="0" izz="0.04"/>')
    config = load_config(path)
    urdf = tmp_path / "walker.urdf"
    urdf.write_text(urdf.read_text().replace('<inertia ixx="0.04"', '<inertia ixx="-0.01"', 1))
    problem = config.problem
    pin_model = next(seg.node.dynamics.model for seg in problem.segments if seg.node.has_control)
    with pytest.raises(SimModelError, match=r"link 'hip' has a rotational inertia that is not positive semi-"):
        build_sim_model(problem, pin_model, robot_urdf(config.text, config.base_dir),
                        ground_height=ground_height_of(problem, config.text), friction=config.friction, dt=config.dt)
