"""Helpers shared by the cross-package tests (process spawning, environment)."""
