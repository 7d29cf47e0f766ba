"""Pictures of solutions: matplotlib figures (:mod:`rh_ddp.viz.plots`) and Meshcat animations."""
