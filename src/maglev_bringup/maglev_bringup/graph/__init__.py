"""The ROS 2 graph: starting it, hosting its nodes, recording it, driving experiments through it, watching it.

=============  =====================================================================
``launcher``   the graph as child processes (`maglev launch`; no rclpy)
``container``  several nodes in one process on one executor (`maglev_container`)
``recorder``   the recorder node: every topic into a bag
``client``     one rclpy node of a command on its own context, and what it asks the graph
``experiment`` the experiment runner and the suite (`maglev experiment`)
``monitor``    the live terminal view (`maglev monitor`)
``view``       the live view in Foxglove: a WebSocket server on the graph (`maglev view`)
=============  =====================================================================

May import: rclpy and the ROS messages, foxglove (foxglove-sdk), maglev_msgs_py,
maglev_bringup.errors, config, scenarios, results, view.
"""
