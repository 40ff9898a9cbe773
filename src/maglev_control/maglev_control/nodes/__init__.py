"""ROS 2 nodes of the control side: sensor, estimator, controller, allocator.

Each is wiring around one stage of maglev_control: parameters (maglev_msgs_py.parameters) and messages
(maglev_msgs_py.cdr, node_tools.Inbox) in, one stage call, messages out, /diagnostics. ``common`` holds
what the four share. May import: rclpy, maglev_msgs_py, the rest of maglev_control.
"""
