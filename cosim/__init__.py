"""Co-simulation of the ship–ridge system: the generic fmpy master (:mod:`cosim.master`, knows
nothing of ice), the OSP/libcosim runner (:mod:`cosim.osp`), the ship scene's system and its
monolithic reference (:mod:`cosim.ship_system`), and the ship run of a scene
(:mod:`cosim.ship_run`)."""
