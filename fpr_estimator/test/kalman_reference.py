"""The estimator's filter as first written (before the step-time work): filterpy's predict/update,
FprModel.evaluate + forward_dynamics per step, eager prediction with a full re-prediction for a
late measurement. Kept unchanged as the oracle that test_kalman_fast.py compares the fast
fpr_estimator.kalman with; not used by the package.

Error-state Kalman filter of the passive architecture's state (q, v_q), driven by the dynamic
model J^T f = M dv_q + c (paper eq. 23, section 5.2) and corrected by MOCAP configurations.
Pure core: no rclpy.

Nominal state: q (n_q + 1, quaternion on the manifold), v_q (n_q, paper coordinates: world-frame
linear and angular velocity), and (model-based filter) a disturbance acceleration b (n_q) that
absorbs the unmodelled forces (mass errors, drag, the drones' CoM offsets).
Error state dx = [dq (n_q: dp world, dtheta world small rotation with h = exp(dtheta) o h_nom,
djoints), dv (n_q), db (n_q)]; after each update the error is injected into the nominal state with
FprModel.integrate and reset to zero (multiplicative form for the orientation).

Prediction over dt: dv_q = M^-1 (J^T f - c) + b (eq. 23) with the latest drone forces f (3n,
world) - the commanded thrust vectors - then v <- v + a dt, q <- q (+) (v + a dt / 2) dt.
Transition of the error (the default "kinematic" form):
  F = [[I + dt [w]x (rotation rows), dt I, dt^2/2 I], [0, I, dt I], [0, 0, I]]
i.e. the model's acceleration enters as a known input and its own dependence on (q, v) is left
out of the covariance propagation; `transition="numerical"` adds the finite-difference Jacobian
of the model's acceleration (2 n_q model evaluations per step) - the benchmark measures both.
Process noise: continuous white acceleration on v (unmodelled forces) and a random walk on b.

The linear algebra of predict/update is filterpy's (filterpy.kalman.predict / update); gating is
on the Mahalanobis distance of the innovation against a chi-square quantile.

Latency: every step stores a snapshot (t, q, v, b, P); a measurement stamped in the past rewinds
to the last snapshot before its stamp, predicts to the stamp with the inputs that were active
then, updates, and re-predicts to the present.
"""

from __future__ import annotations

import bisect
import math
from collections import Counter, deque
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import predict as kf_predict
from filterpy.kalman import update as kf_update
from scipy.stats import chi2

from fpr_model import quaternion as quat
from fpr_model.model import FprModel, InvalidStateError


@dataclass
class FilterConfig:
    """Noise and behaviour parameters (SI units; *_density are continuous spectral densities,
    the standard deviation of the rate per sqrt(Hz))."""

    model_based: bool = True
    #: white acceleration on v_q: linear [m/s^2/sqrt(Hz)], angular and joints [rad/s^2/sqrt(Hz)]
    #: (defaults tuned on the model plant with 10 % mass error, 1 mm / 0.5 deg at 200 Hz)
    accel_density_linear: float = 0.05
    accel_density_angular: float = 0.15
    accel_density_joint: float = 0.15
    #: random walk of the disturbance acceleration b [(m|rad)/s^3/sqrt(Hz)], 0 disables b
    disturbance_density: float = 0.3
    #: random walk of forces on the drones [N/s/sqrt(Hz)], entering b through M^-1 J^T
    disturbance_force_density: float = 0.0
    #: acceleration noise when no (fresh) force input is known: constant-velocity behaviour
    cv_accel_density_linear: float = 0.5
    cv_accel_density_angular: float = 1.5
    cv_accel_density_joint: float = 1.5
    #: default measurement noise (1 sigma) when the measurement carries no covariance
    sigma_position_m: float = 1e-3
    sigma_rotation_rad: float = math.radians(0.5)
    sigma_joint_rad: float = math.radians(0.7)
    #: initial velocity and disturbance uncertainty (1 sigma)
    sigma_velocity0: float = 0.5
    sigma_disturbance0: float = 1.0
    #: integration sub-step [s] and history kept for late measurements [s]
    max_dt_s: float = 0.005
    history_s: float = 0.25
    #: forces older than this [s] are not used (the filter falls back to constant velocity)
    input_timeout_s: float = 0.1
    #: innovation gate: chi-square probability; after this many consecutive rejections the
    #: filter re-initialises from the measurement (it was the filter that was wrong)
    gate_probability: float = 0.9999
    gate_max_consecutive: int = 40
    #: estimate flagged stale when the last accepted measurement is older than this [s]
    stale_after_s: float = 0.1
    #: "kinematic" (F without the model's state derivatives) or "numerical"
    transition: str = "kinematic"

    def validate(self) -> None:
        for name in (
            "accel_density_linear",
            "accel_density_angular",
            "accel_density_joint",
            "disturbance_density",
            "disturbance_force_density",
            "cv_accel_density_linear",
            "cv_accel_density_angular",
            "cv_accel_density_joint",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name}: must be finite and >= 0, got {v}")
        for name in (
            "sigma_position_m",
            "sigma_rotation_rad",
            "sigma_joint_rad",
            "sigma_velocity0",
            "sigma_disturbance0",
            "max_dt_s",
            "history_s",
            "input_timeout_s",
            "stale_after_s",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name}: must be finite and > 0, got {v}")
        if not 0.5 < self.gate_probability < 1.0:
            raise ValueError(f"gate_probability: must be in (0.5, 1), got {self.gate_probability}")
        if self.gate_max_consecutive < 1:
            raise ValueError("gate_max_consecutive: must be >= 1")
        if self.transition not in ("kinematic", "numerical"):
            raise ValueError(f"transition: 'kinematic' or 'numerical', got {self.transition!r}")


@dataclass
class UpdateResult:
    accepted: bool
    reason: str = ""
    #: squared Mahalanobis distance of the innovation (NaN when not computed)
    nis: float = math.nan
    innovation: np.ndarray | None = None


@dataclass
class Estimate:
    """State at time t_s: q, v_q, covariance (2 n_q) of (dq, dv), seconds since the last accepted
    measurement, stale flag, and whether a fresh force input drove the prediction."""

    t_s: float
    q: np.ndarray
    v: np.ndarray
    covariance: np.ndarray
    measurement_age_s: float
    stale: bool
    input_fresh: bool


@dataclass
class _Snapshot:
    t: float
    q: np.ndarray
    v: np.ndarray
    b: np.ndarray
    P: np.ndarray


@dataclass
class FilterStats:
    counts: Counter = field(default_factory=Counter)
    accepted: int = 0
    last_nis: float = math.nan
    nis_mean: float = math.nan  # exponential mean over ~100 updates
    innovation_rms: np.ndarray | None = None  # exponential rms per component
    consecutive_rejections: int = 0


class FprKalmanFilter:
    """The dynamic-model (or, with config.model_based False, constant-velocity) error-state
    Kalman filter. Times are seconds on one clock (the measurements' stamps)."""

    def __init__(self, model: FprModel, config: FilterConfig | None = None):
        self.model = model
        self.cfg = config or FilterConfig()
        self.cfg.validate()
        n = model.n_q
        self.n_q = n
        self.with_b = self.cfg.model_based and (
            self.cfg.disturbance_density > 0.0 or self.cfg.disturbance_force_density > 0.0
        )
        self.dim = 3 * n if self.with_b else 2 * n
        self.H = np.zeros((n, self.dim))
        self.H[:, :n] = np.eye(n)
        self.gate_d2 = float(chi2.ppf(self.cfg.gate_probability, n))
        self.stats = FilterStats()
        self.initialized = False
        self.t = math.nan
        self.q = model.nominal_configuration()
        self.v = np.zeros(n)
        self.b = np.zeros(n)
        self.P = np.eye(self.dim)
        self.t_last_measurement = -math.inf
        self._history: deque[_Snapshot] = deque()
        self._input_t: list[float] = []
        self._input_f: list[np.ndarray] = []
        self._input_fresh = False
        c = self.cfg
        self._R_default = np.diag(
            [c.sigma_position_m**2] * 3
            + [c.sigma_rotation_rad**2] * 3
            + [c.sigma_joint_rad**2] * (n - 6)
        )
        self._qa_model = np.array(
            [c.accel_density_linear**2] * 3
            + [c.accel_density_angular**2] * 3
            + [c.accel_density_joint**2] * (n - 6)
        )
        self._qa_cv = np.array(
            [c.cv_accel_density_linear**2] * 3
            + [c.cv_accel_density_angular**2] * 3
            + [c.cv_accel_density_joint**2] * (n - 6)
        )

    # ------------------------------------------------------------------------------ inputs
    def set_input(self, t_s: float, forces_world_n: np.ndarray) -> bool:
        """Drone forces f (3n, world, N) applied from time t_s on. Returns False (and counts
        "bad_input") for a malformed or non-finite vector, which is ignored."""
        f = np.asarray(forces_world_n, dtype=float).reshape(-1)
        if f.shape != (3 * self.model.n,) or not np.all(np.isfinite(f)) or not math.isfinite(t_s):
            self.stats.counts["bad_input"] += 1
            return False
        i = bisect.bisect_right(self._input_t, t_s)
        self._input_t.insert(i, t_s)
        self._input_f.insert(i, f)
        # prune inputs older than the history (keep the one active at its start)
        horizon = (self.t if math.isfinite(self.t) else t_s) - self.cfg.history_s
        k = bisect.bisect_right(self._input_t, horizon) - 1
        if k > 0:
            del self._input_t[:k]
            del self._input_f[:k]
        return True

    def _input_at(self, t: float) -> np.ndarray | None:
        i = bisect.bisect_right(self._input_t, t) - 1
        if i < 0 or t - self._input_t[i] > self.cfg.input_timeout_s:
            return None
        return self._input_f[i]

    # ------------------------------------------------------------------------- prediction
    def _accel(self, q: np.ndarray, v: np.ndarray, f: np.ndarray) -> np.ndarray:
        ev = self.model.evaluate(q, v)
        return self.model.forward_dynamics(ev, f)

    def _step(self, dt: float) -> None:
        """One prediction step of the nominal state and of P over dt [s]."""
        n = self.n_q
        f = self._input_at(self.t) if self.cfg.model_based else None
        self._input_fresh = f is not None
        if f is not None:
            a = self._accel(self.q, self.v, f)
            if self.with_b:
                a = a + self.b
            qa = self._qa_model
        else:
            a = np.zeros(n)
            qa = self._qa_cv
        F = np.eye(self.dim)
        F[0:n, n : 2 * n] = dt * np.eye(n)
        # world-frame rotation error: d(dtheta)/dt = d(omega) + omega x dtheta
        w = self.v[3:6]
        F[3:6, 3:6] += dt * np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        if self.with_b and f is not None:
            F[0:n, 2 * n : 3 * n] = 0.5 * dt * dt * np.eye(n)
            F[n : 2 * n, 2 * n : 3 * n] = dt * np.eye(n)
        if f is not None and self.cfg.transition == "numerical":
            A = self._accel_jacobian(f, a - (self.b if self.with_b else 0.0))
            F[n : 2 * n, 0 : 2 * n] += dt * A
            F[0:n, 0 : 2 * n] += 0.5 * dt * dt * A
        # continuous white acceleration: Q = qa [[dt^3/3, dt^2/2], [dt^2/2, dt]] per component
        Q = np.zeros((self.dim, self.dim))
        idx = np.arange(n)
        Q[idx, idx] = qa * dt**3 / 3.0
        Q[idx, idx + n] = Q[idx + n, idx] = qa * dt**2 / 2.0
        Q[idx + n, idx + n] = qa * dt
        if self.with_b:
            Q[idx + 2 * n, idx + 2 * n] = self.cfg.disturbance_density**2 * dt
            # a force random walk w on the drones moves b by M^-1 J^T w (eq. 23)
            ev = self.model.evaluate(self.q, self.v)
            Minv = np.linalg.inv(ev.M)
            Q[2 * n :, 2 * n :] += (
                self.cfg.disturbance_force_density**2 * dt * Minv @ ev.J.T @ ev.J @ Minv.T
            )
        _, self.P = kf_predict(np.zeros(self.dim), self.P, F, Q)
        self.q = self.model.integrate(self.q, self.v + 0.5 * dt * a, dt)
        self.v = self.v + dt * a
        self.t += dt

    def _accel_jacobian(self, f: np.ndarray, a0: np.ndarray) -> np.ndarray:
        """d(accel)/d(dq, dv) by forward differences on the manifold (n_q x 2 n_q)."""
        n = self.n_q
        A = np.empty((n, 2 * n))
        eps = 1e-6
        for k in range(n):
            e = np.zeros(n)
            e[k] = eps
            A[:, k] = (self._accel(self.model.integrate(self.q, e, 1.0), self.v, f) - a0) / eps
            A[:, n + k] = (self._accel(self.q, self.v + e, f) - a0) / eps
        return A

    def _snapshot(self) -> None:
        self._history.append(_Snapshot(self.t, self.q.copy(), self.v.copy(), self.b.copy(), self.P))
        horizon = self.t - self.cfg.history_s
        while len(self._history) > 1 and self._history[1].t <= horizon:
            self._history.popleft()

    def predict_to(self, t_s: float) -> bool:
        """Advance the estimate to t_s in sub-steps of at most max_dt_s. A time before the
        current one changes nothing and is counted ("time_backwards"); returns False then."""
        if not self.initialized:
            return False
        if not math.isfinite(t_s) or t_s < self.t - 1e-12:
            self.stats.counts["time_backwards"] += 1
            return False
        span = t_s - self.t
        if span <= 1e-12:
            return True
        n_steps = max(1, math.ceil(span / self.cfg.max_dt_s - 1e-9))
        dt = span / n_steps
        for _ in range(n_steps):
            try:
                self._step(dt)
            except (InvalidStateError, np.linalg.LinAlgError, ValueError) as exc:
                # never leave NaN behind: drop the model for this step (constant velocity)
                self.stats.counts["model_error"] += 1
                self._last_error = str(exc)
                self.q = self.model.integrate(self.q, self.v, dt)
                self.t += dt
        self.t = t_s
        self._snapshot()
        return True

    # ----------------------------------------------------------------------------- update
    def _reject(self, reason: str) -> UpdateResult:
        self.stats.counts[reason] += 1
        return UpdateResult(False, reason)

    def initialize(self, t_s: float, q_meas: np.ndarray, R: np.ndarray | None = None) -> None:
        c = self.cfg
        n = self.n_q
        self.t = t_s
        self.q = np.array(q_meas, dtype=float)
        self.q[3:7] = quat.normalized(self.q[3:7])
        self.v = np.zeros(n)
        self.b = np.zeros(n)
        P = np.zeros((self.dim, self.dim))
        P[:n, :n] = self._R_default if R is None else R
        P[n : 2 * n, n : 2 * n] = c.sigma_velocity0**2 * np.eye(n)
        if self.with_b:
            P[2 * n :, 2 * n :] = c.sigma_disturbance0**2 * np.eye(n)
        self.P = P
        self.t_last_measurement = t_s
        self.initialized = True
        self._history.clear()
        self._snapshot()

    def update(self, t_s: float, q_meas: np.ndarray, R: np.ndarray | None = None) -> UpdateResult:
        """Fuse a measured configuration q (n_q + 1) stamped t_s (its exposure time), with
        covariance R (n_q x n_q, tangent space; None: the configured default). Rejections are
        counted by reason: nan, non_unit_quaternion, bad_covariance, out_of_order, duplicate,
        too_old (older than the history), outlier (Mahalanobis gate)."""
        q_meas = np.asarray(q_meas, dtype=float)
        n = self.n_q
        if q_meas.shape != (n + 1,) or not np.all(np.isfinite(q_meas)) or not math.isfinite(t_s):
            return self._reject("nan")
        if abs(float(np.linalg.norm(q_meas[3:7])) - 1.0) > 0.01:
            return self._reject("non_unit_quaternion")
        if R is not None:
            R = np.asarray(R, dtype=float)
            if R.shape != (n, n) or not np.all(np.isfinite(R)):
                return self._reject("bad_covariance")
            R = 0.5 * (R + R.T)
            try:
                np.linalg.cholesky(R)
            except np.linalg.LinAlgError:
                return self._reject("bad_covariance")
        q_meas = q_meas.copy()
        q_meas[3:7] /= np.linalg.norm(q_meas[3:7])
        if not self.initialized:
            self.initialize(t_s, q_meas, R)
            self.stats.accepted += 1
            return UpdateResult(True, "initialized")
        if t_s == self.t_last_measurement:
            return self._reject("duplicate")
        if t_s < self.t_last_measurement:
            return self._reject("out_of_order")
        t_now = self.t
        if t_s < t_now:
            # late measurement: rewind to the last snapshot at or before its stamp
            k = None
            for i in range(len(self._history) - 1, -1, -1):
                if self._history[i].t <= t_s:
                    k = i
                    break
            if k is None:
                return self._reject("too_old")
            saved = (self.t, self.q, self.v, self.b, self.P, list(self._history))
            s = self._history[k]
            while len(self._history) > k + 1:
                self._history.pop()
            self.t, self.q, self.v, self.b, self.P = s.t, s.q.copy(), s.v.copy(), s.b.copy(), s.P
        else:
            saved = None
        self.predict_to(t_s)
        res = self._correct(t_s, q_meas, self._R_default if R is None else R)
        if not res.accepted and saved is not None:
            self.t, self.q, self.v, self.b, self.P, hist = saved
            self._history = deque(hist)
            return res
        if t_now > self.t:
            self.predict_to(t_now)
        return res

    def _correct(self, t_s: float, q_meas: np.ndarray, R: np.ndarray) -> UpdateResult:
        n = self.n_q
        y = self.model.difference(self.q, q_meas)
        S = self.P[:n, :n] + R
        try:
            d2 = float(y @ np.linalg.solve(S, y))
        except np.linalg.LinAlgError:
            return self._reject("numerical")
        st = self.stats
        st.last_nis = d2
        if not d2 <= self.gate_d2:
            st.consecutive_rejections += 1
            if st.consecutive_rejections >= self.cfg.gate_max_consecutive:
                st.counts["reinitialized"] += 1
                st.consecutive_rejections = 0
                self.initialize(t_s, q_meas, R)
                return UpdateResult(True, "reinitialized", d2, y)
            res = self._reject("outlier")
            res.nis, res.innovation = d2, y
            return res
        dx, P = kf_update(np.zeros(self.dim), self.P, y, R, self.H)
        q_new = self.model.integrate(self.q, dx[:n], 1.0)
        v_new = self.v + dx[n : 2 * n]
        b_new = self.b + dx[2 * n :] if self.with_b else self.b
        if not (
            np.all(np.isfinite(q_new)) and np.all(np.isfinite(v_new)) and np.all(np.isfinite(P))
        ):
            return self._reject("numerical")
        self.q, self.v, self.b = q_new, v_new, b_new
        self.P = 0.5 * (P + P.T)
        self.t_last_measurement = t_s
        st.consecutive_rejections = 0
        st.accepted += 1
        a = 0.01
        st.nis_mean = d2 if math.isnan(st.nis_mean) else (1 - a) * st.nis_mean + a * d2
        y2 = y * y
        st.innovation_rms = (
            np.sqrt(y2)
            if st.innovation_rms is None
            else np.sqrt((1 - a) * st.innovation_rms**2 + a * y2)
        )
        self._history[-1] = _Snapshot(self.t, self.q.copy(), self.v.copy(), self.b.copy(), self.P)
        return UpdateResult(True, "", d2, y)

    # ----------------------------------------------------------------------------- output
    def estimate(self) -> Estimate:
        """The current estimate (call predict_to first for a given time)."""
        n = self.n_q
        age = self.t - self.t_last_measurement if self.initialized else math.inf
        return Estimate(
            t_s=self.t,
            q=self.q.copy(),
            v=self.v.copy(),
            covariance=self.P[: 2 * n, : 2 * n].copy(),
            measurement_age_s=age,
            stale=(not self.initialized) or age > self.cfg.stale_after_s,
            input_fresh=self._input_fresh,
        )

    @property
    def disturbance(self) -> np.ndarray:
        """Estimated unmodelled acceleration b (n_q), zeros without the disturbance state."""
        return self.b.copy()


def drone_forces_from_commands(thrust_n: np.ndarray, attitude_xyzw: np.ndarray) -> np.ndarray:
    """f (3n, world, N): f_i = thrust_i z_i, z_i the body z (FLU) of drone i's attitude (ENU)
    (the controller's eq. 31-34 read backwards)."""
    thrust = np.asarray(thrust_n, dtype=float).reshape(-1)
    att = np.asarray(attitude_xyzw, dtype=float).reshape(-1, 4)
    out = np.empty((thrust.size, 3))
    for i in range(thrust.size):
        out[i] = thrust[i] * quat.rotate(quat.normalized(att[i]), np.array([0.0, 0.0, 1.0]))
    return out.reshape(-1)
