"""Robot description loader, kinematics and dynamics of flying parallel robots (Six et al. 2021,
eq. 2-34), quaternion maths and trajectories. Pure Python + Pinocchio, no rclpy.
"""
