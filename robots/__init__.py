"""Robot specifications, one module per robot (installed as ``rh_ddp.robots``), each on :mod:`rh_ddp.legged`.

A robot module names its URDF (in ``rh_ddp.urdf``) or example-robot-data robot, its contacts, impact,
relabelling, disturbance and costs, and builds its tasks with :func:`rh_ddp.legged.legged_problem`.

- :mod:`rh_ddp.robots.two_link_walker`: the planar compass walker of the paper's section 5.2;
  :mod:`rh_ddp.robots.two_link_walker_builtin` reads its config form of earlier versions;
- :mod:`rh_ddp.robots.solo12_landing`: Solo12 landing from a small jump.
"""

#: ``[robot] builtin = NAME`` in a config (the form of earlier versions): NAME -> the module of this package whose
#: ``builtin_config(robot_table, doc, source)`` writes such a config out as an ordinary one.
BUILTIN_CONFIGS = {"two_link_walker": "two_link_walker_builtin"}
