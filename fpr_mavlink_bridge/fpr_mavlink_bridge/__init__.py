"""Per-drone relay that runs on each onboard computer: fpr_msgs/DroneCommand to PX4 over MAVLink 2
(offboard attitude/thrust), status back.
"""
