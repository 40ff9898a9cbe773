"""Results: bags, runs, the paper's metrics, Table 3, the figures of Section 4 and the report.

=============  =====================================================================
``bag``        rosbag2 bags (MCAP) through rosbags: write, read, recover after a kill
``completeness``  whether a bag is whole: every block on every block topic, or what is missing
``runs``       a run: per-control-step arrays, from a bag or an in-process log
``metrics``    the quality gauges of Sec. 4.3.1 on a run's arrays
``tables``     Table 3 beside the paper's values (text and JSON)
``figures``    Figs. 11-15, the switching run and the currents, as PNG
``report``     report.md and report.html of a set of runs
=============  =====================================================================

May import: maglev_bringup.errors, config, scenarios; maglev_msgs_py.contract and .cdr (no rclpy); maglev_control
(law names, the stage factory for the differentiator delay). No rclpy: a bag is read and
written with rosbags, so results work on a machine without ROS.
"""
