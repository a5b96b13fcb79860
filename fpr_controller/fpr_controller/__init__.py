"""Cascade controller of a flying parallel robot (paper section 4 and 5.3): computed-torque PID
outer loop and per-drone thrust/attitude set-points.
"""
