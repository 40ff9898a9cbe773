"""The live view's pure part: what the Foxglove bridge (`maglev view`) shows and how it answers a client.

============  =====================================================================
``channels``  the channel table (Foxglove topic, JSON schema, which fields of which ROS
              message, decimation), the decimator, and message data -> JSON dicts
``params``    the parameter bridging policy (``/maglev/controller.kp`` <-> node and
              parameter), values to and from Foxglove, and the checks of a client's input,
              each failure one line a client sees as a status message
============  =====================================================================

The rclpy and foxglove-sdk side (subscriptions, parameter services, the WebSocket server) is
:mod:`maglev_bringup.graph.view`.

May import: maglev_msgs_py.contract and .cdr, maglev_control.laws (the law names). No rclpy, no
foxglove: everything here is plain data and is tested without a graph.
"""
