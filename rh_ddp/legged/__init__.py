r"""Legged robots from any URDF: contact dynamics, rigid impacts and manifold costs on Pinocchio.

A user's robot is a Pinocchio model (a URDF, or a robot name from example-robot-data), a set of contact frames
per mode, the impacting frame(s), and a disturbance on the post-impact velocity. This package turns them into the
models of :mod:`rh_ddp.problem` with analytic derivatives; :func:`legged_problem` assembles a
:class:`~rh_ddp.problem.HybridProblem`. The core never imports this package (it needs only ``problem.state``).
Loading a robot checks its inertias (:func:`check_inertias`: finite, non-negative masses and positive
semi-definite inertias, named by link, and a positive definite joint-space mass matrix, else the joints that carry
no inertia are named); a misspelt frame or joint gets its close matches.

One concept a module; every public name is importable from here (``from rh_ddp.legged import ContactDynamics``):

- :mod:`~rh_ddp.legged.state`: the state space x = [q; v] on the configuration manifold (:class:`MultibodyState`);
- :mod:`~rh_ddp.legged.model`, :mod:`~rh_ddp.legged.inertias`, :mod:`~rh_ddp.legged.robot`: a Pinocchio model's
  frames, joints, actuation, mass and weight; the inertia checks; loading a robot (:func:`load_robot`);
- :mod:`~rh_ddp.legged.contacts`: contact types and rows, anchors, redundancy, what the ground can give
  (:class:`ContactForceLimits`, :func:`contact_cone_rows`);
- :mod:`~rh_ddp.legged.point_rows`, :mod:`~rh_ddp.legged.backends`: planar and redundant point contacts on
  selected world rows, and the backend (Pinocchio's contact models or those rows) a model picks once when it is
  built;
- :mod:`~rh_ddp.legged.dynamics`: the contact dynamics of a mode and its Euler step (:class:`ContactDynamics`);
- :mod:`~rh_ddp.legged.disturbances`, :mod:`~rh_ddp.legged.impact`: relabellings and velocity disturbances, the
  impact reset (:class:`ImpactReset`) and the touchdown condition (:class:`ContactHeightConstraint`);
- :mod:`~rh_ddp.legged.costs`, :mod:`~rh_ddp.legged.force_limits`: the manifold costs, and the contact-force
  limits held in them (:class:`ContactForcePenalty`, :class:`ContactForceBarrier`);
- :mod:`~rh_ddp.legged.statics`, :mod:`~rh_ddp.legged.builder`: torques at rest, and the problem builder
  (:class:`Impact`, :func:`legged_gait_problem`);
- :mod:`~rh_ddp.legged.tasks`, :mod:`~rh_ddp.legged.falls`: what the robot modules (``robots/``) and the configs
  (:mod:`rh_ddp.config`) share to set a task up (warm starts, zero-torque motions, swing-foot inverse kinematics)
  and judge it (fall rules), once.

Models keep Pinocchio ``Data`` as scratch space: their outputs depend only on their inputs, but one instance
must not be shared between threads.
"""

from ..integrators import DEFAULT_INTEGRATOR
from .builder import Impact, legged_gait_problem, legged_problem
from .contacts import BAUMGARTE_OMEGA, CONTACT_ROWS, PLANAR_XZ, ContactForceLimits, contact_cone_rows
from .costs import FrameTranslationTerm, ManifoldRunningCost, ManifoldTerminalCost
from .disturbances import DisturbanceFunction, Relabelling, VelocityDisturbance, linear_relabelling
from .dynamics import ContactDynamics
from .falls import base_tilt, fall_rule, frame_heights
from .force_limits import (CONTACT_FORCE_BARRIER_RELAXATION, CONTACT_FORCE_BARRIER_WEIGHT, CONTACT_FORCE_MARGIN,
                           CONTACT_FORCE_WEIGHT, CONTACT_NORMAL_MARGIN, ContactForceBarrier,
                           ContactForcePenalty, with_contact_force_limits)
from .impact import ContactHeightConstraint, ImpactReset
from .inertias import check_inertias
from .model import (LOCAL, LWA, actuation_matrix, as_pin_model, frame_id, frame_positions, has_free_flyer,
                    robot_weight, unnormalised_joint)
from .robot import NAME_SUFFIXES, VENDOR_PREFIXES, RobotModel, load_example_robot, load_robot
from .state import MultibodyState, is_vector_space
from .statics import static_torque_ratio, static_torques
from .tasks import (AUTO_PD_DAMPING, AUTO_PD_FREQUENCY, inertia_scaled_gains, joint_inverse_inertia, lift_to_touchdown,
                    mode_pd_gains, pd_warm_start, raise_frames, stable_pd_gains, zero_torque_motion)

__all__ = ["AUTO_PD_DAMPING", "AUTO_PD_FREQUENCY", "BAUMGARTE_OMEGA", "CONTACT_FORCE_BARRIER_RELAXATION", "CONTACT_FORCE_BARRIER_WEIGHT",
           "CONTACT_FORCE_MARGIN", "CONTACT_FORCE_WEIGHT", "CONTACT_NORMAL_MARGIN", "CONTACT_ROWS", "ContactDynamics",
           "ContactForceBarrier", "ContactForceLimits", "ContactForcePenalty", "ContactHeightConstraint",
           "DEFAULT_INTEGRATOR", "DisturbanceFunction", "FrameTranslationTerm", "Impact", "ImpactReset", "LOCAL", "LWA",
           "ManifoldRunningCost", "ManifoldTerminalCost", "MultibodyState", "NAME_SUFFIXES", "PLANAR_XZ",
           "Relabelling", "RobotModel", "VENDOR_PREFIXES", "VelocityDisturbance", "actuation_matrix", "as_pin_model",
           "base_tilt", "check_inertias", "contact_cone_rows", "fall_rule", "frame_heights", "frame_id",
           "frame_positions", "has_free_flyer", "inertia_scaled_gains", "is_vector_space", "joint_inverse_inertia", "legged_gait_problem", "legged_problem",
           "lift_to_touchdown", "linear_relabelling", "load_example_robot", "load_robot", "mode_pd_gains", "pd_warm_start",
           "raise_frames", "robot_weight", "stable_pd_gains", "static_torque_ratio", "static_torques",
           "unnormalised_joint", "with_contact_force_limits", "zero_torque_motion"]
