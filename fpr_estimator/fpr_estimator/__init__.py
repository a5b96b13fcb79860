"""MOCAP ingestion and a dynamic-model Kalman filter for flying parallel robots (paper section
5.2).
"""
