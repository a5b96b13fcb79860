"""Cascade controller of a flying parallel robot (paper section 4 and 5.3): computed-torque PID
outer loop and per-drone thrust/attitude set-points; and the issue-8 baseline (per-drone position
control to f_i(q_d), no FPR model) sharing the same block 3, limits and safety. The laws are
in laws/ (one interface), the safety supervisor in supervisor.py.
"""
