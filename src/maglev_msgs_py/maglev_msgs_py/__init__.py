"""maglev_msgs_py: the interface contract of the maglev graph, and what every node shares.

``contract`` (the one source of names: topics, services, nodes, message layouts, QoS numbers, the time base
of stamps; plain data), ``cdr`` (the data path's JointState as CDR bytes, and the batches of the decimated
copies; no rclpy), ``qos`` (the rclpy profiles of the contract), ``convert`` (messages to numpy and back),
``parameters`` (declaring parameters with descriptors, all-or-nothing validation), ``node_tools`` (a node's
main and spin loop, raw inputs, /diagnostics, the one-line start-up error), ``scheduling`` (SCHED_FIFO for a
node process's threads, MAGLEV_RT_PRIORITY; no rclpy), ``decimate`` (keeping one message per 1/rate s of
stamps, and the decimated copies of the data topics for live views; no rclpy).

May import: numpy, threadpoolctl (``scheduling``), rclpy and common_interfaces (``qos``, ``convert``,
``parameters``, ``node_tools``);
nothing of the other maglev packages.
"""
