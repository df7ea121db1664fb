"""Co-simulation of the ship–ridge system: the generic fmpy master (:mod:`ridge_cosim.master`, knows
nothing of ice), the OSP/libcosim runner (:mod:`ridge_cosim.osp`), the ship scene's system and its
monolithic reference (:mod:`ridge_cosim.ship_system`), and the ship run of a scene
(:mod:`ridge_cosim.ship_run`)."""
