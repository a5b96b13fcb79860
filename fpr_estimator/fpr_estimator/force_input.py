"""The filter's force input: the drone forces f (3n, world, N) by time, and the drones' lag
between the commanded force and the one they apply (FilterConfig.input_lag_s, input_lag_mode,
thrust_lag_s; docs/estimator.md). The prediction of eq. 23 reads the applied force at a time
with ForceInputs.at. Also the commanded force of a drone from its thrust and attitude (the
controller's eq. 31-34 read backwards). Pure numpy, no rclpy.
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from fpr_estimator.filter_config import FilterConfig
from fpr_model import quaternion as quat

#: stamps this close [s] are one time: float seconds from nanosecond stamps (and clocks) differ
#: by rounding (kalman.py fuses measurements by the same rule)
SAME_TIME_S = 5e-10


def _magnitude_direction(f: np.ndarray, held: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Each drone's force f (3n) as |f_i| (n) and unit f_i / |f_i| (3n); a drone without thrust
    keeps its direction in `held` (zero without one)."""
    f3 = f.reshape(-1, 3)
    # scaled by the largest component: a finite absurd force (1e300 N) keeps a finite norm, so
    # the prediction's divergence check sees it, not a NaN direction
    s = np.max(np.abs(f3), axis=1)
    ok = s > 1e-9
    d = np.zeros_like(f3)
    a = np.zeros(f3.shape[0])
    u = f3[ok] / s[ok, None]
    n = np.linalg.norm(u, axis=1)
    d[ok] = u / n[:, None]
    a[ok] = s[ok] * n
    if held is not None and not ok.all():
        d[~ok] = held.reshape(-1, 3)[~ok]
    return a, d.reshape(-1)


def _decay(h: float, tau: float) -> tuple[float, float]:
    """A first-order lag of time constant tau [s] over h [s]: e^(-h/tau) and its mean over
    [0, h] (both 0 for tau = 0: no lag)."""
    if tau <= 0.0:
        return 0.0, 0.0
    e = math.exp(-h / tau)
    return e, tau / h * (1.0 - e)


def _scaled_unit(a: np.ndarray, x: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """a_i x_i / |x_i| per drone (3n); where x_i vanishes, along `fallback` instead."""
    x3 = x.reshape(-1, 3)
    nx = np.linalg.norm(x3, axis=1)
    ok = nx > 1e-9
    out = fallback.reshape(-1, 3) * a[:, None]
    out[ok] = x3[ok] * (a[ok] / nx[ok])[:, None]
    return out.reshape(-1)


class ForceInputs:
    """The inputs by time: the commanded forces (cmd), the lag's state at that time (x: the
    force the drones apply then, or in "direction" mode [direction 3n, magnitude n]) and the
    force the prediction uses until the next input (f). Lists in time order, one entry per
    input time."""

    def __init__(self, n_drones: int, cfg: FilterConfig):
        self.n_drones = n_drones
        self.cfg = cfg
        self.t: list[float] = []
        self.cmd: list[np.ndarray] = []
        self.x: list[np.ndarray] = []
        self.f: list[np.ndarray] = []

    def add(self, t_s: float, f: np.ndarray) -> None:
        """The commanded forces f (3n, world, N, checked finite by the caller) from t_s [s] on."""
        i = bisect.bisect_right(self.t, t_s)
        if i > 0 and t_s - self.t[i - 1] <= SAME_TIME_S:
            # a newer command for the same time supersedes the earlier one (the node sends the
            # whole force vector on each drone's command: in lockstep, n at one stamp)
            i -= 1
            self.cmd[i] = self.x[i] = self.f[i] = f
        else:
            self.t.insert(i, t_s)
            self.cmd.insert(i, f)
            self.x.insert(i, f)
            self.f.insert(i, f)
        if self.cfg.input_lag_s > 0.0:
            for k in range(i, len(self.t)):  # usually just the new last one
                self._lag(k)

    def prune(self, horizon_s: float) -> None:
        """Drop the inputs older than horizon_s [s], but the one active at horizon_s."""
        k = bisect.bisect_right(self.t, horizon_s) - 1
        if k > 0:
            del self.t[:k]
            del self.cmd[:k]
            del self.x[:k]
            del self.f[:k]

    def _lag(self, k: int) -> None:
        """The drones' applied force at input k: x' = (u - x) / tau, u the commanded force held
        since input k - 1. The prediction uses x's mean over each input's interval: exact for
        interval k - 1 (now closed by t_k), for interval k as long as the last one (the commands'
        period) until input k + 1 closes it. Without a recent predecessor x = u.

        input_lag_mode "direction": x is each drone's thrust direction and magnitude instead: the
        direction lagged by input_lag_s towards the commanded unit vector u_i / |u_i| (held
        where |u_i| = 0), the magnitude by thrust_lag_s towards |u_i| (at once for 0); the
        applied force is the magnitude's mean over the interval along the direction's mean,
        normalised (first order in the tilt, as an attitude P loop)."""
        tau = self.cfg.input_lag_s
        u = self.cmd[k]
        h = self.t[k] - self.t[k - 1] if k > 0 else math.inf
        fresh = 0.0 < h <= self.cfg.input_timeout_s
        if self.cfg.input_lag_mode == "vector":
            if not fresh:
                self.x[k] = self.f[k] = u
                return
            e = math.exp(-h / tau)
            m = tau / h * (1.0 - e)  # mean of e^(-s/tau) over s in [0, h]
            u_prev, x_prev = self.cmd[k - 1], self.x[k - 1]
            x = u_prev + (x_prev - u_prev) * e
            self.x[k] = x
            self.f[k - 1] = u_prev + (x_prev - u_prev) * m
            self.f[k] = u + (x - u) * m
            return
        a, d = _magnitude_direction(u, None)
        if not fresh:
            self.x[k] = np.concatenate([d, a])  # [direction 3n, magnitude n]
            self.f[k] = u
            return
        n3 = 3 * self.n_drones
        xp = self.x[k - 1]
        dx_prev, ax_prev = xp[:n3], xp[n3:]
        a_prev, d_prev = _magnitude_direction(self.cmd[k - 1], dx_prev)
        ed, md = _decay(h, tau)
        ea, ma = _decay(h, self.cfg.thrust_lag_s)
        dx = d_prev + (dx_prev - d_prev) * ed
        ax = a_prev + (ax_prev - a_prev) * ea
        a, d = _magnitude_direction(u, dx)
        self.x[k] = np.concatenate([dx, ax])
        self.f[k - 1] = _scaled_unit(
            a_prev + (ax_prev - a_prev) * ma, d_prev + (dx_prev - d_prev) * md, d_prev
        )
        self.f[k] = _scaled_unit(a + (ax - a) * ma, d + (dx - d) * md, d)

    def at(self, t: float) -> np.ndarray | None:
        """The force (3n, world, N) the prediction uses at t [s]: the last input's (lagged),
        None without one or when it is older than input_timeout_s."""
        i = bisect.bisect_right(self.t, t) - 1
        if i < 0 or t - self.t[i] > self.cfg.input_timeout_s:
            return None
        return self.f[i]


def drone_force_from_command(thrust_n: float, attitude_xyzw) -> tuple[float, float, float]:
    """f_i (world, N) = thrust_i z_i, z_i the body z (FLU) of the attitude (ENU, x y z w; made
    unit here). Plain floats: the node calls it on every drone command. Raises ValueError for a
    zero or non-finite quaternion."""
    t = float(thrust_n)
    zx, zy, zz = quat.z_axis(attitude_xyzw)
    return (t * zx, t * zy, t * zz)


def drone_forces_from_commands(thrust_n: np.ndarray, attitude_xyzw: np.ndarray) -> np.ndarray:
    """f (3n, world, N): f_i = thrust_i z_i for every drone (drone_force_from_command; the
    controller's eq. 31-34 read backwards)."""
    thrust = np.asarray(thrust_n, dtype=float).reshape(-1)
    att = np.asarray(attitude_xyzw, dtype=float).reshape(-1, 4)
    out = np.empty((thrust.size, 3))
    for i in range(thrust.size):
        out[i] = drone_force_from_command(thrust[i], att[i])
    return out.reshape(-1)
