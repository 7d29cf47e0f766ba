"""An independent replay of rh-ddp's plans in MuJoCo (``rh-ddp simulate``; needs the ``sim`` extra).

- :mod:`rh_ddp.sim.model`: the plan's URDF compiled by MuJoCo, contact spheres, ground, motors, and the checks
  against Pinocchio (mass, centre of mass, mass matrix, frames, accelerations);
- :mod:`rh_ddp.sim.joint_map`: Pinocchio's x = [q; v] <-> MuJoCo's (qpos, qvel);
- :mod:`rh_ddp.sim.run`: a stored policy executed in MuJoCo as a robot would run it;
- :mod:`rh_ddp.sim.event_policy`: an event-triggered plan of :mod:`rh_ddp.events` executed the same way, switched
  at the foot contact MuJoCo detects;
- :mod:`rh_ddp.sim.report`: the metrics of a run, the table, the JSON and the result file.
"""
