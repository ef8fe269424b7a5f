"""The winch controller as plain Python (no rclpy): the PT1 filter, the paper's laws and the
``Command`` answer (:mod:`control.laws`), the deployment law (:mod:`control.deployment`) and the
release rules (:mod:`control.release`). Every loop runs this code: the ROS node
(:mod:`ros_nodes.controller`), the offline closed loop (:mod:`cosim`) and the optimiser."""
