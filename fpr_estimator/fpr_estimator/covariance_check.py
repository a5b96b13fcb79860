"""A measurement's covariance R as the filter accepts it (kalman._checked): n x n, finite,
symmetric positive definite; symmetrised. Pure numpy/LAPACK, no rclpy."""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg.lapack import dpotrf


class CovarianceCheck:
    """Checks R, remembering the last one accepted: fpr_mocap sends R with every configuration,
    the same one until its fit re-linearises, and an R equal byte for byte to the last accepted
    one is that one (the checks cost ~90 us a measurement with cold caches)."""

    def __init__(self) -> None:
        self.key: bytes | None = None  # the last accepted input's bytes
        self.checked: np.ndarray | None = None  # it, symmetrised; never written into

    def forget(self) -> None:
        """Check the next R afresh."""
        self.key = self.checked = None

    def accepted(self, R, n: int) -> np.ndarray | None:
        """R symmetrised when it is an n x n finite positive definite matrix, else None."""
        R = np.asarray(R, dtype=float)
        if R.shape != (n, n):
            return None
        key = R.tobytes()
        if key == self.key:
            return self.checked
        # one reduction for NaN or Inf, LAPACK's Cholesky for positive definiteness
        if not math.isfinite(float(R.sum())):
            return None
        R = 0.5 * (R + R.T)
        if dpotrf(R, lower=1, clean=0)[1] != 0:
            return None
        self.key, self.checked = key, R
        return R
