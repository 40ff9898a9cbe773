"""The in-process simulation: the graph's five stages called in the graph's order, and Table 3.

==============  ====================================================================
``simulation``  ClosedLoop: plate -> sensor -> estimator -> controller -> allocator
``table3``      one named experiment in-process (`maglev sim`), and Table 3's 25 cells
==============  ====================================================================

May import: maglev_control, maglev_plant_sim, maglev_bringup.errors, config, scenarios,
results. No rclpy.
"""
