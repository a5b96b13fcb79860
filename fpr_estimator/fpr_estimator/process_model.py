"""The error state's linear model over one prediction step of dt [s] (kalman.py): the kinematic
transition F and the process noise Q, and the small cache the filter keeps them in (dt is the
same every step of a steady flight). Pure numpy, no rclpy.

Error state dx = [dq (n_q), dv (n_q), db (n_q, with the disturbance state), dkappa (with the
force effectiveness)]. The kinematic transition,
  F = [[I, dt I, dt^2/2 I], [0, I, dt I], [0, 0, I]],
lets the model's acceleration (eq. 23) enter as a known input; the filter writes the parts that
change every step into it (the rotation rows' dt [w]x, kappa's column). Process noise:
continuous white acceleration of density qa on v,
  Q = qa [[dt^3/3, dt^2/2], [dt^2/2, dt]] per coordinate,
plus the random walks of b (disturbance_density^2 dt) and kappa (force_scale_density^2 dt).
"""

from __future__ import annotations

import numpy as np


class BoundedCache(dict):
    """A dict of at most `limit` + 1 entries: put() empties it first when it is fuller (a clock
    whose dt varies would otherwise grow it without end)."""

    def __init__(self, limit: int = 32):
        super().__init__()
        self.limit = limit

    def put(self, key, value):
        """Store value under key and return it."""
        if len(self) > self.limit:
            self.clear()
        self[key] = value
        return value


def kinematic_transition(dim: int, n_q: int, dt: float, b_drives_v: bool) -> np.ndarray:
    """F (dim x dim) over dt [s]; b_drives_v: the disturbance b enters v and q (the disturbance
    state with a force input)."""
    n = n_q
    F = np.eye(dim)
    F[0:n, n : 2 * n] = dt * np.eye(n)
    if b_drives_v:
        F[0:n, 2 * n : 3 * n] = 0.5 * dt * dt * np.eye(n)
        F[n : 2 * n, 2 * n : 3 * n] = dt * np.eye(n)
    return F


def white_acceleration_noise(
    dim: int,
    n_q: int,
    dt: float,
    accel_density_sq: np.ndarray,
    disturbance_density: float | None = None,
    force_scale_density: float | None = None,
) -> np.ndarray:
    """Q (dim x dim) over dt [s]: the white acceleration's squared density accel_density_sq
    (n_q, per coordinate, [(m|rad)^2/s^4/Hz], fpr_estimator.noise) on (dq, dv); b's random walk
    at disturbance_density (None: no b state), kappa's (the last coordinate) at
    force_scale_density (None: no kappa state)."""
    n = n_q
    qa = accel_density_sq
    Q = np.zeros((dim, dim))
    idx = np.arange(n)
    Q[idx, idx] = qa * dt**3 / 3.0
    Q[idx, idx + n] = Q[idx + n, idx] = qa * dt**2 / 2.0
    Q[idx + n, idx + n] = qa * dt
    if disturbance_density is not None:
        Q[idx + 2 * n, idx + 2 * n] = disturbance_density**2 * dt
    if force_scale_density is not None:
        Q[dim - 1, dim - 1] = force_scale_density**2 * dt
    return Q
