"""MuJoCo simulator of a flying parallel robot with emulated PX4 autopilots over MAVLink, MOCAP
output and /clock.
"""
