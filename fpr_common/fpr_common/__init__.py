"""Pieces shared by every fpr node, the onboard relay included (light: rclpy only): the topic
and QoS table, parameter tables, the nodes' main, the stamp window, lifecycle request checks."""
