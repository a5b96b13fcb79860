"""Pieces shared by every fpr node, the onboard relay included (light: rclpy only)."""
