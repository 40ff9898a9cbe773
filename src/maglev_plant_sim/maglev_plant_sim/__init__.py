"""maglev_plant_sim: the simulated test bed (the "truth"), its faults, its current driver, and the plate_sim node.

``truth`` (every parameter of the plant, with its reason), ``plate`` (the plate stage: 3-DOF rigid body,
magnets, sensors, bending mode, stops), ``faults`` (the paper's faults and the bad-data kinds, and how
they are scheduled), ``driver`` (the current driver's watchdog), ``stepper`` (how the plate steps in a
graph: start, lockstep and real-time protocols, landing), ``factory`` (the plate from a parameters
dictionary), ``plate_node`` (the node: wiring around the plate and its stepper).

May import: numpy, maglev_common (the kernels' compiler, the model it perturbs, the sampling helpers),
maglev_msgs_py (the contract; ``plate_node`` also its node runtime); nothing of maglev_control or maglev_bringup;
only ``plate_node`` imports rclpy.
"""
