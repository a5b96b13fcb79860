"""Shared by every fpr node: the stamp window (fpr_common.stamp_window). No rclpy import."""
