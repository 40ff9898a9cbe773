"""maglev_bringup: everything a user runs around the core: parameters, experiments, the graph, results, `maglev`.

Layers, from the bottom; a module imports only from its own layer and the layers below it
(and from maglev_msgs_py, maglev_common, maglev_control and maglev_plant_sim):

=================  ==========================================================================
``errors``         every error of the package, each a message of one line
``config``         the one parameters file (``config/maglev.yaml``), read without ROS
``scenarios``      the experiments of Section 4 as data (``scenarios/*.yaml``), validated
``results/``       bags, runs, metrics, Table 3, figures and the report; no rclpy
``offline/``       the in-process simulation and Table 3; no rclpy
``sweep/``         the tuning studies of Sec. 4.1 (Figs. 4, 6, 7, 8) on Dask, on top of ``offline`` and
                   ``results``; no rclpy
``analysis/``      whether a loop is stable before running it: the closed loop linearised about its hover
                   from the stages' own step, its poles and margins (``maglev stability``), beside
                   ``sweep`` (whose points it predicts); no rclpy
``view/``          the live view's pure part: its channels, the parameter naming and the checks of a
                   client's input (`maglev view`); no rclpy
``graph/``         the ROS 2 graph: launcher, container, recorder, experiment runner, monitor, the live
                   view's server (foxglove-sdk)
``cli/``           the `maglev` command, one module per command; imports the others, nothing
                   imports it
=================  ==========================================================================

``offline`` (and ``sweep``, ``analysis``) and ``graph`` are side by side: neither imports the other.
"""
