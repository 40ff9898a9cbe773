"""maglev_control: the controllers' side of the paper, as pure stages (no rclpy), and their ROS nodes.

The stages, by concept: ``algdiff`` and ``recursive_fir`` (algebraic differentiators, Appendix A),
``lti`` and ``filters`` (discretisation, notch, low-passes), ``observer`` (the MBC chain (10), Fig. 10a),
``estimation`` (every law's estimates at once, Sec. 3.3), ``laws`` ((7), (14), (17), (19), (21) and the
controller selection), ``allocation`` ((11), (12), (18)), ``sensor`` (conditioning, (3), (4)),
``trajectory`` (degree-5 references), ``layout`` (the input choices and the estimates vector's fields by
name, which ``estimation`` and ``laws`` share); ``stages`` builds them from a parameters dictionary;
``liftoff``, ``pairing`` and ``messages`` are the policy and protocol the nodes and the in-process
loop share. ``design_cli`` is `maglev design`.

May import: numpy, scipy, maglev_common (the kernels' compiler, the model of Table 2, the parameters helpers),
maglev_msgs_py.contract (names and layouts). Only ``nodes/`` imports rclpy
(and maglev_msgs_py's ROS helpers); nothing here imports maglev_plant_sim or maglev_bringup.
"""
