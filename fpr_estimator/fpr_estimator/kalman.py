"""Error-state Kalman filter of the passive architecture's state (q, v_q), driven by the dynamic
model J^T f = M dv_q + c (paper eq. 23, section 5.2) and corrected by MOCAP configurations.
Pure core: no rclpy.

Nominal state: q (n_q + 1, quaternion on the manifold), v_q (n_q, paper coordinates: world-frame
linear and angular velocity), and (model-based filter) a disturbance acceleration b (n_q) that
absorbs the unmodelled forces (mass errors, drag, the drones' CoM offsets), and optionally
(force_scale_density > 0) a force effectiveness kappa: the drones apply kappa times the commanded
forces (battery sag, thrust curve, payload mass; PX4 estimates its hover thrust for the same
reason), dv_q = M^-1 (kappa J^T f - c) + b.
Error state dx = [dq (n_q: dp world, dtheta world small rotation with h = exp(dtheta) o h_nom,
djoints), dv (n_q), db (n_q), dkappa]; after each update the error is injected into the nominal
state with FprModel.integrate and reset to zero (multiplicative form for the orientation).

Prediction over dt: dv_q = M^-1 (J^T f - c) + b (eq. 23) with the latest drone forces f (3n,
world) - the commanded thrust vectors, lagged as the drones apply them (force_input.py) - then
v <- v + a dt, q <- q (+) (v + a dt / 2) dt.
Transition of the error (the default "kinematic" form, process_model.py):
  F = [[I + dt [w]x (rotation rows), dt I, dt^2/2 I], [0, I, dt I], [0, 0, I]]
i.e. the model's acceleration enters as a known input and its own dependence on (q, v) is left
out of the covariance propagation; `transition="numerical"` adds the finite-difference Jacobian
of the model's acceleration (2 n_q model evaluations per step) - the benchmark measures both.
Process noise (process_model.py): continuous white acceleration on v (unmodelled forces) and a
random walk on b, plus (disturbance_force_density) b's walk shaped by forces on the drones.

The covariance algebra is filterpy's predict/update (P <- F P F^T + Q; Joseph-form update)
written out for this filter's structure, since it runs every 5 ms step on the critical path of the
lockstep flight: H = [I 0 0] makes H P H^T, P H^T and (I - K H) slices of P, and the gain comes
from one LAPACK Cholesky solve (dposv, no inverse) that also gives the Mahalanobis distance
y^T S^-1 y of the innovation, gated against a chi-square quantile. filterpy's generic functions
cost more than the arithmetic here (identity matrices built per call, inv(S), dense products
with H); they stay the reference the tests compare with (test_kalman_fast.py). The
acceleration of eq. 23 comes from one articulated-body pass (fpr_model.forward_terms), equal
to evaluate() + forward_dynamics() to rounding.

Latency: every step stores a snapshot (t, q, v, b, P); a measurement stamped in the past rewinds
to the last snapshot before its stamp, predicts to the stamp with the inputs that were active
then, updates, and re-predicts to the present. predict_to() itself is lazy: it records the target
and the prediction runs when the state is read (q, v, P, estimate()) or a measurement arrives, so
a measurement one step late (the MOCAP latency in the lockstep flight) does not pay for a
prediction it would throw away; the snapshots, sub-steps and inputs used are those of an eager
prediction, the results the same.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg.lapack import dposv
from scipy.stats import chi2

from fpr_estimator import noise
from fpr_estimator.covariance_check import CovarianceCheck
from fpr_estimator.filter_config import (  # noqa: F401  (their home was here)
    DEGREE_PARAMETERS,
    INPUT_LAG_MODES,
    FilterConfig,
    filter_config_from_parameters,
)
from fpr_estimator.force_input import (  # noqa: F401  (their home was here)
    SAME_TIME_S,
    ForceInputs,
    drone_force_from_command,
    drone_forces_from_commands,
)
from fpr_estimator.process_model import (
    BoundedCache,
    kinematic_transition,
    white_acceleration_noise,
)
from fpr_model import quaternion as quat
from fpr_model.forward_terms import (
    force_acceleration_map,
    forward_acceleration,
    forward_acceleration_force_gain,
)
from fpr_model.model import (
    FprModel,
    InvalidStateError,
    difference_configuration,
    integrate_configuration,
)

#: stamps this close [s] to a state's time are that time (force_input.SAME_TIME_S): fusing
#: "1e-16 s earlier" would rewind a whole step
_SAME_TIME_S = SAME_TIME_S


#: longest prediction integrated step by step [s]; beyond it the time jumps (see _advance)
MAX_PREDICTION_S = 2.0

#: no flying robot's velocity [m/s | rad/s] nor disturbance acceleration [m/s^2 | rad/s^2]
#: comes near this (Euclidean norm over the coordinates): a prediction beyond it has diverged
#: (see _advance)
MAX_STATE_MAGNITUDE = 1.0e3
_MAX_STATE_SQ = MAX_STATE_MAGNITUDE**2


def _bounded(x: np.ndarray) -> bool:
    """|x| finite and below MAX_STATE_MAGNITUDE (a NaN compares False). One dot product: it
    runs on every prediction sub-step."""
    return float(x.dot(x)) < _MAX_STATE_SQ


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
    measurement, stale flag, whether a fresh force input drove the prediction, and the
    disturbance acceleration b (n_q; empty without the disturbance state) and the force
    effectiveness kappa (1 without its state) with its standard deviation (0 without)."""

    t_s: float
    q: np.ndarray
    v: np.ndarray
    covariance: np.ndarray
    measurement_age_s: float
    stale: bool
    input_fresh: bool
    disturbance: np.ndarray = field(default_factory=lambda: np.zeros(0))
    force_scale: float = 1.0
    force_scale_sigma: float = 0.0


@dataclass
class _Snapshot:
    t: float
    q: np.ndarray
    v: np.ndarray
    b: np.ndarray
    P: np.ndarray
    k: float = 1.0


@dataclass
class FilterStats:
    counts: Counter = field(default_factory=Counter)
    accepted: int = 0
    last_nis: float = math.nan
    nis_mean: float = math.nan  # exponential mean over ~100 updates
    consecutive_rejections: int = 0
    #: prediction sub-steps computed (re-predictions after a late measurement included)
    prediction_steps: int = 0
    #: rewinds to a snapshot for a late measurement
    rewinds: int = 0
    _innovation_ms: np.ndarray | None = None
    #: the accepted innovations not folded into _innovation_ms yet (add_innovation)
    _innovations: list = field(default_factory=list)

    #: the innovation's exponential mean weight (~100 updates)
    EMA_WEIGHT = 0.01
    #: fold the pending innovations when this many have gathered unread
    _FOLD_AT = 1000

    def add_innovation(self, y: np.ndarray) -> None:
        """An accepted update's innovation y (never written into afterwards). Kept, and folded
        into the exponential mean when it is read: the mean is for /diagnostics (1 Hz), and its
        four numpy calls cost the step ~10 us with cold caches on every measurement."""
        self._innovations.append(y)
        if len(self._innovations) >= self._FOLD_AT:
            self._fold()

    def _fold(self) -> None:
        a = self.EMA_WEIGHT
        ms = self._innovation_ms
        for y in self._innovations:  # in order: the same numbers as folding each at once
            y2 = y * y
            ms = y2 if ms is None else (1 - a) * ms + a * y2
        self._innovation_ms = ms
        self._innovations.clear()

    @property
    def innovation_ms(self) -> np.ndarray | None:
        """Exponential mean of the squared innovation per component (its root: innovation_rms)."""
        if self._innovations:
            self._fold()
        return self._innovation_ms

    @property
    def innovation_rms(self) -> np.ndarray | None:
        """Exponential rms of the innovation per component (tangent space: m, rad)."""
        return None if self.innovation_ms is None else np.sqrt(self.innovation_ms)


class FprKalmanFilter:
    """The dynamic-model (or, with config.model_based False, constant-velocity) error-state
    Kalman filter. Times are seconds on one clock (the measurements' stamps)."""

    #: the force-shaped noise's G G^T is re-evaluated when an orientation quaternion component
    #: or a joint [rad] has moved more than this since (~0.02 rad of rotation: G changes by
    #: ~1 %, b's noise density is a tuning figure of one digit); 0: every step
    force_map_tolerance: float = 0.01

    def __init__(self, model: FprModel, config: FilterConfig | None = None):
        self.model = model
        self.cfg = config or FilterConfig()
        self.cfg.validate()
        n = model.n_q
        self.n_q = n
        self.with_b = self.cfg.model_based and (
            self.cfg.disturbance_density > 0.0 or self.cfg.disturbance_force_density > 0.0
        )
        #: b's force-shaped process noise rate d_f^2 (0: off)
        self._qbf = self.cfg.disturbance_force_density**2 if self.with_b else 0.0
        # G G^T of the force-shaped noise and the configuration it was evaluated at
        self._ggt: np.ndarray | None = None
        self._ggt_q: list[float] | None = None  # orientation and joints (q[3:])
        self.with_k = self.cfg.model_based and self.cfg.force_scale_density > 0.0
        self.dim = (3 * n if self.with_b else 2 * n) + (1 if self.with_k else 0)
        self._ik = self.dim - 1  # kappa's index in the error state (with_k)
        self.H = np.zeros((n, self.dim))
        self.H[:, :n] = np.eye(n)
        self.gate_d2 = float(chi2.ppf(self.cfg.gate_probability, n))
        self.stats = FilterStats()
        self.initialized = False
        # the computed state (time _t) and the prediction targets not computed yet (> _t)
        self._t = math.nan
        self._pending: list[float] = []
        self._q = model.nominal_configuration()
        self._v = np.zeros(n)
        self._b = np.zeros(n)
        self._k = 1.0
        self._P = np.eye(self.dim)
        self.t_last_measurement = -math.inf
        self._history: deque[_Snapshot] = deque()
        self._rot_index = np.ravel_multi_index(
            ([3, 3, 4, 4, 5, 5], [4, 5, 3, 5, 3, 4]), (self.dim, self.dim)
        )
        self._rhs = np.empty((n, self.dim + 1), order="F")
        # F and Q per (dt, force input known): dt is the same every step in a steady flight
        self._F_cache = BoundedCache()
        self._Q_cache = BoundedCache()
        # the same plus the force-shaped noise at the current G (cleared when G changes)
        self._Qf_cache = BoundedCache()
        # the drone forces by time and their lag (fpr_estimator.force_input)
        self._inputs = ForceInputs(model.n, self.cfg)
        self._input_fresh = False
        # per coordinate: the group's values, the robot's own overrides (its description's
        # `estimator:` block), joint_overrides by joint name (fpr_estimator.noise)
        nd = noise.resolve(self.cfg, model.joint_names, model.description.estimator_joint_overrides)
        self._R_default = np.diag(nd.measurement_variance)
        self._covariance = CovarianceCheck()  # a measurement's R (_checked)
        self._qa_model = nd.accel_model
        self._qa_cv = nd.accel_cv

    # ------------------------------------------------------------------------------ state
    @property
    def t(self) -> float:
        """Time of the estimate [s] (predictions requested by predict_to included)."""
        return self._pending[-1] if self._pending else self._t

    @property
    def q(self) -> np.ndarray:
        self._materialize()
        return self._q

    @property
    def v(self) -> np.ndarray:
        self._materialize()
        return self._v

    @property
    def b(self) -> np.ndarray:
        self._materialize()
        return self._b

    @property
    def force_scale(self) -> float:
        """Force effectiveness kappa (1 without its state)."""
        self._materialize()
        return self._k

    @property
    def P(self) -> np.ndarray:  # noqa: N802 - the covariance's usual name
        self._materialize()
        return self._P

    def _materialize(self) -> None:
        """Run the pending predictions, each to its target with its snapshot (as eagerly)."""
        while self._pending:
            self._advance(self._pending.pop(0))

    # ------------------------------------------------------------------------------ inputs
    def set_input(self, t_s: float, forces_world_n: np.ndarray) -> bool:
        """Drone forces f (3n, world, N) applied from time t_s on. Returns False (and counts
        "bad_input") for a malformed or non-finite vector, which is ignored."""
        f = np.asarray(forces_world_n, dtype=float).reshape(-1)
        # one reduction: a NaN or Inf anywhere makes the sum non-finite
        if f.shape != (3 * self.model.n,) or not math.isfinite(float(f.sum()) + t_s):
            self.stats.counts["bad_input"] += 1
            return False
        # the pending predictions use the inputs known when they were requested
        self._materialize()
        self._inputs.add(t_s, f)
        # prune inputs older than the history (keep the one active at its start)
        self._inputs.prune((self.t if math.isfinite(self.t) else t_s) - self.cfg.history_s)
        return True

    # ------------------------------------------------------------------------- prediction
    def _accel(self, q: np.ndarray, v: np.ndarray, f: np.ndarray) -> np.ndarray:
        return forward_acceleration(self.model, q, v, f)

    def _transition(self, dt: float, forced: bool) -> np.ndarray:
        """The kinematic F for dt (cached; the rotation block is refilled by _step)."""
        F = self._F_cache.get((dt, forced))
        if F is None:
            # with kappa, its column (0.5 dt^2 g, dt g) is written by _step (g changes)
            F = kinematic_transition(self.dim, self.n_q, dt, self.with_b and forced)
            self._F_cache.put((dt, forced), F)
        return F

    def _process_noise(self, dt: float, forced: bool) -> np.ndarray:
        """Continuous white acceleration (the model's density with a force input, the constant
        velocity's without) and the random walks of b and kappa (cached per dt)."""
        Q = self._Q_cache.get((dt, forced))
        if Q is None:
            c = self.cfg
            Q = white_acceleration_noise(
                self.dim,
                self.n_q,
                dt,
                self._qa_model if forced else self._qa_cv,
                c.disturbance_density if self.with_b else None,
                c.force_scale_density if self.with_k else None,
            )
            self._Q_cache.put((dt, forced), Q)
        return Q

    def _step(self, dt: float) -> None:
        """One prediction step of the nominal state and of P over dt [s]."""
        n = self.n_q
        self.stats.prediction_steps += 1
        f = self._inputs.at(self._t) if self.cfg.model_based else None
        forced = f is not None
        self._input_fresh = forced
        g = None
        if forced:
            if self.with_k:
                a, g = forward_acceleration_force_gain(self.model, self._q, self._v, f, self._k)
            else:
                a = self._accel(self._q, self._v, f)  # a new array
            if self.with_b:
                a += self._b
        else:
            a = np.zeros(n)
        F = self._transition(dt, forced)
        if self.with_k:
            # kappa's column: d(dv)/d(kappa) = g (zero without a force input)
            ik = self._ik
            if g is None:
                F[0 : 2 * n, ik] = 0.0
            else:
                F[n : 2 * n, ik] = dt * g
                F[0:n, ik] = (0.5 * dt * dt) * g
        # world-frame rotation error: d(dtheta)/dt = d(omega) + omega x dtheta
        w0, w1, w2 = self._v[3:6].tolist()
        # F[3, 4], F[3, 5], F[4, 3], F[4, 5], F[5, 3], F[5, 4] in one assignment
        F.flat[self._rot_index] = (-dt * w2, dt * w1, dt * w2, -dt * w0, -dt * w1, dt * w0)
        if forced and self.cfg.transition == "numerical":
            fk = f * self._k if self.with_k else f
            A = self._accel_jacobian(fk, a - (self._b if self.with_b else 0.0))
            F = F.copy()
            F[n : 2 * n, 0 : 2 * n] += dt * A
            F[0:n, 0 : 2 * n] += 0.5 * dt * dt * A
        # ndarray.dot rather than @: less call overhead at these sizes (the step runs at 200 Hz)
        Q = self._process_noise(dt, forced)
        if self._qbf:
            # the numerical transition's Jacobian ran the dynamics at perturbed states since
            Q = self._with_force_shaped_noise(
                Q, dt, forced, prepared=forced and self.cfg.transition != "numerical"
            )
        self._P = F.dot(self._P).dot(F.T) + Q
        a *= dt  # the velocity increment from here on
        v0 = self._v
        self._v = v0 + a
        self._q = integrate_configuration(self._q, 0.5 * (v0 + self._v), dt)
        self._t += dt

    def _with_force_shaped_noise(
        self, Q: np.ndarray, dt: float, forced: bool, prepared: bool
    ) -> np.ndarray:
        """Q plus b's random walk driven by forces on the drones, d_f^2 dt G G^T on b, with
        G = M^-1 J^T (n_q x 3n, eq. 23) at the step's start configuration, re-evaluated when
        the orientation or a joint has moved by more than force_map_tolerance (G does not
        depend on the position nor the velocity); the sum is cached per (dt, forced) until G is
        re-evaluated. `prepared`: this step's forward dynamics ran at that (q, v)
        (fpr_model.forward_terms)."""
        q = self._q
        # on floats: four numpy calls on a 6-vector cost more than the comparison, every step
        q_now, q_lin = q[3:].tolist(), self._ggt_q
        tol = self.force_map_tolerance
        moved = q_lin is None
        if not moved:
            # a plain loop: a generator in any() cost ~15 us a step with cold caches (its own code)
            for a, b in zip(q_now, q_lin, strict=True):
                if abs(a - b) > tol:
                    moved = True
                    break
        if moved:
            G = force_acceleration_map(self.model, q, self._v, prepared=prepared)
            self._ggt = G.dot(G.T)
            self._ggt_q = q_now
            self._Qf_cache.clear()
        key = (dt, forced)
        Qf = self._Qf_cache.get(key)
        if Qf is None:
            n = self.n_q
            Qf = Q.copy()
            Qf[2 * n : 3 * n, 2 * n : 3 * n] += (self._qbf * dt) * self._ggt
            self._Qf_cache.put(key, Qf)
        return Qf

    def _accel_jacobian(self, f: np.ndarray, a0: np.ndarray) -> np.ndarray:
        """d(accel)/d(dq, dv) by forward differences on the manifold (n_q x 2 n_q)."""
        n = self.n_q
        A = np.empty((n, 2 * n))
        eps = 1e-6
        for k in range(n):
            e = np.zeros(n)
            e[k] = eps
            A[:, k] = (self._accel(self.model.integrate(self._q, e, 1.0), self._v, f) - a0) / eps
            A[:, n + k] = (self._accel(self._q, self._v + e, f) - a0) / eps
        return A

    def _snapshot(self) -> None:
        # by reference: the filter replaces q, v, b and P, it never writes into them
        self._history.append(_Snapshot(self._t, self._q, self._v, self._b, self._P, self._k))
        horizon = self._t - self.cfg.history_s
        while len(self._history) > 1 and self._history[1].t <= horizon:
            self._history.popleft()

    def predict_to(self, t_s: float) -> bool:
        """Advance the estimate to t_s in sub-steps of at most max_dt_s (computed when the state
        is next read or updated). A time before the current one changes nothing and is counted
        ("time_backwards"); returns False then."""
        if not self.initialized:
            return False
        if not math.isfinite(t_s) or t_s < self.t - 1e-12:
            self.stats.counts["time_backwards"] += 1
            return False
        if t_s - self.t > 1e-12:
            self._pending.append(t_s)
        return True

    def _advance(self, t_s: float) -> None:
        """Predict the computed state from _t to t_s now (t_s >= _t), snapshot at t_s."""
        span = t_s - self._t
        if span <= 1e-12:
            return
        if span > MAX_PREDICTION_S:
            # a clock jump or a stamp from the far past/future (e.g. a simulation-time stamp on a
            # wall-clock node): predicting 1e9 s in max_dt_s steps would hang the node. The
            # estimate is long stale by then; predict MAX_PREDICTION_S and jump the rest. (Not by
            # recursing on _t + MAX_PREDICTION_S: at wall-clock times ~1.8e9 s that sum minus _t
            # rounds to more than MAX_PREDICTION_S again, and the recursion never ended.)
            self.stats.counts["prediction_capped"] += 1
            span = MAX_PREDICTION_S
        n_steps = max(1, math.ceil(span / self.cfg.max_dt_s - 1e-9))
        dt = span / n_steps
        for _ in range(n_steps):
            q0 = self._q  # _step assigns a new array, never writes into this one
            try:
                self._step(dt)
            except (InvalidStateError, np.linalg.LinAlgError, ValueError):
                # never leave NaN behind: drop the model for this step (constant velocity)
                self.stats.counts["model_error"] += 1
                if _bounded(self._v):
                    self._q = self.model.integrate(self._q, self._v, dt)
                self._t += dt
            # a bounded v keeps q finite (the exponential map of a finite step): v and b suffice
            if not (_bounded(self._v) and _bounded(self._b)):
                self._diverge(q0, t_s)
                return
        self._t = t_s
        self._snapshot()

    def _diverge(self, q_last: np.ndarray, t_s: float) -> None:
        """The prediction ran away (inputs that do not fit the measurements, or none to hold it):
        counted ("diverged"), and the filter starts again at the next measurement. Until then
        the estimate is q_last at rest, stale, at t_s. Before this, the node died of it (a
        math domain error in the configuration's exponential map at an infinite velocity)."""
        self.stats.counts["diverged"] += 1
        self.initialized = False
        self._pending.clear()
        self._history.clear()
        self._q = q_last
        self._v = np.zeros(self.n_q)
        self._b = np.zeros(self.n_q)
        self._k = 1.0
        self._P = np.eye(self.dim)
        self._t = t_s

    # ----------------------------------------------------------------------------- update
    def _reject(self, reason: str) -> UpdateResult:
        self.stats.counts[reason] += 1
        return UpdateResult(False, reason)

    def initialize(self, t_s: float, q_meas: np.ndarray, R: np.ndarray | None = None) -> None:
        c = self.cfg
        n = self.n_q
        self._t = t_s
        self._pending.clear()
        q = np.array(q_meas, dtype=float)
        q[3:7] = quat.normalized(q[3:7])
        self._q = q
        self._v = np.zeros(n)
        self._b = np.zeros(n)
        self._k = 1.0
        P = np.zeros((self.dim, self.dim))
        P[:n, :n] = self._R_default if R is None else R
        P[n : 2 * n, n : 2 * n] = c.sigma_velocity0**2 * np.eye(n)
        if self.with_b:
            P[2 * n : 3 * n, 2 * n : 3 * n] = c.sigma_disturbance0**2 * np.eye(n)
        if self.with_k:
            P[self._ik, self._ik] = c.sigma_force_scale0**2
        self._P = P
        self.t_last_measurement = t_s
        self.initialized = True
        self._history.clear()
        self._snapshot()

    def update(self, t_s: float, q_meas: np.ndarray, R: np.ndarray | None = None) -> UpdateResult:
        """Fuse a measured configuration q (n_q + 1) stamped t_s (its exposure time), with
        covariance R (n_q x n_q, tangent space; None: the configured default). Rejections are
        counted by reason: nan, non_unit_quaternion, bad_covariance, out_of_order, duplicate,
        too_old (older than the history), outlier (Mahalanobis gate)."""
        checked = self._checked(t_s, q_meas, R)
        if isinstance(checked, str):
            return self._reject(checked)
        q_meas, R = checked
        if not self.initialized:
            self.initialize(t_s, q_meas, R)
            self.stats.accepted += 1
            return UpdateResult(True, "initialized")
        if t_s == self.t_last_measurement:
            return self._reject("duplicate")
        if t_s < self.t_last_measurement:
            return self._reject("out_of_order")
        t_now = self.t
        t_fuse = t_s  # the state time the measurement is fused at
        if abs(t_s - self._t) <= _SAME_TIME_S:
            t_fuse = self._t
        else:
            for tp in self._pending:
                if abs(t_s - tp) <= _SAME_TIME_S:
                    t_fuse = tp
                    break
        saved = None
        if t_fuse < self._t:
            # late measurement: rewind to the last snapshot at or before its stamp
            k = None
            for i in range(len(self._history) - 1, -1, -1):
                if self._history[i].t <= t_fuse + _SAME_TIME_S:
                    k = i
                    break
            if k is None:
                return self._reject("too_old")
            if abs(self._history[k].t - t_fuse) <= _SAME_TIME_S:
                t_fuse = self._history[k].t
            saved = self._save()
            self.stats.rewinds += 1
            s = self._history[k]
            while len(self._history) > k + 1:
                self._history.pop()
            self._t, self._q, self._v, self._b, self._P, self._k = s.t, s.q, s.v, s.b, s.P, s.k
            self._pending.clear()
        elif t_fuse < t_now:
            # stamped within the pending predictions (typically: one step late): compute those
            # up to the stamp, the later ones are redone after the update
            while self._pending and self._pending[0] <= t_fuse:
                self._advance(self._pending.pop(0))
            saved = self._save()
            self._pending.clear()
        else:
            self._materialize()
        self._advance(t_fuse)
        res = self._correct(t_fuse, t_s, q_meas, self._R_default if R is None else R)
        if not res.accepted and saved is not None:
            self._restore(saved)
            return res
        if t_now > self._t:
            self._advance(t_now)
        return res

    def _checked(
        self, t_s: float, q_meas: np.ndarray, R: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray | None] | str:
        """update's input checks: (q with a unit quaternion, R symmetrised), or the rejection
        reason (nan, non_unit_quaternion, bad_covariance)."""
        q_meas = np.asarray(q_meas, dtype=float)
        n = self.n_q
        if q_meas.shape != (n + 1,) or not math.isfinite(t_s):
            return "nan"
        # on Python floats, one array built at the end (as the configuration maps, fpr_model.model):
        # each numpy call here (sum, slice, dot, copy, slice assignment) cost more than its
        # arithmetic, several times more with the caches a shared CPU leaves cold
        ql = q_meas.tolist()
        # one sum: a NaN or Inf anywhere makes it non-finite
        if not math.isfinite(sum(ql)):
            return "nan"
        x, y, z, w = ql[3:7]
        h_norm = math.sqrt(x * x + y * y + z * z + w * w)
        if abs(h_norm - 1.0) > 0.01:
            return "non_unit_quaternion"
        if R is not None:
            R = self._covariance.accepted(R, n)
            if R is None:
                return "bad_covariance"
        ql[3:7] = (x / h_norm, y / h_norm, z / h_norm, w / h_norm)
        return np.array(ql), R

    def _save(self) -> tuple:
        return (
            self._t,
            self._q,
            self._v,
            self._b,
            self._P,
            self._k,
            list(self._history),
            list(self._pending),
        )

    def _restore(self, saved: tuple) -> None:
        self._t, self._q, self._v, self._b, self._P, self._k, hist, pending = saved
        self._history = deque(hist)
        self._pending = pending

    def _correct(
        self, t_fuse: float, t_stamp: float, q_meas: np.ndarray, R: np.ndarray
    ) -> UpdateResult:
        n = self.n_q
        P = self._P
        y = difference_configuration(self._q, q_meas)
        S = P[:n, :n] + R  # H P H^T + R, H = [I 0 0]
        # one Cholesky solve (LAPACK dposv: numpy's solve costs 3x more in call overhead here)
        # for S^-1 [y, H P]: the Mahalanobis distance and the gain K = P H^T S^-1 = (S^-1 H P)^T
        rhs = self._rhs
        rhs[:, 0] = y
        rhs[:, 1:] = P[:n, :]
        _, X, info = dposv(S, rhs)
        if info != 0:  # S not positive definite: the covariance has gone wrong
            return self._reject("numerical")
        d2 = float(y.dot(X[:, 0]))
        st = self.stats
        st.last_nis = d2
        if not d2 <= self.gate_d2:
            st.consecutive_rejections += 1
            if st.consecutive_rejections >= self.cfg.gate_max_consecutive:
                st.counts["reinitialized"] += 1
                st.consecutive_rejections = 0
                self.initialize(t_fuse, q_meas, R)
                self.t_last_measurement = t_stamp
                return UpdateResult(True, "reinitialized", d2, y)
            res = self._reject("outlier")
            res.nis, res.innovation = d2, y
            return res
        K = X[:, 1:].T
        # K [y, H P] in one product: the correction dx = K y and K H P
        KR = K.dot(rhs)
        dx = KR[:, 0]
        # Joseph form (I - K H) P (I - K H)^T + K R K^T with K H = [K 0 0]: with A = (I - K H) P,
        # A - A H^T K^T + K R K^T = A - (A[:, :n] - K R) K^T (one product fewer)
        AP = P - KR[:, 1:]
        P = AP - (AP[:, :n] - K.dot(R)).dot(K.T)
        # one reduction: a NaN or Inf anywhere makes the sum non-finite (the state was finite,
        # so a finite correction dx keeps it so; integrate_configuration raises on a bad quaternion)
        if not math.isfinite(float(dx.sum() + P.sum())):
            return self._reject("numerical")
        try:
            q_new = integrate_configuration(self._q, dx[:n], 1.0)
        except ValueError:  # a finite but absurd rotation correction (overflow)
            return self._reject("numerical")
        v_new = self._v + dx[n : 2 * n]
        b_new = self._b + dx[2 * n : 3 * n] if self.with_b else self._b
        if self.with_k:
            c = self.cfg
            self._k = min(max(self._k + float(dx[self._ik]), c.force_scale_min), c.force_scale_max)
        self._q, self._v, self._b = q_new, v_new, b_new
        self._P = 0.5 * (P + P.T)
        self.t_last_measurement = t_stamp
        st.consecutive_rejections = 0
        st.accepted += 1
        a = st.EMA_WEIGHT
        st.nis_mean = d2 if math.isnan(st.nis_mean) else (1 - a) * st.nis_mean + a * d2
        st.add_innovation(y)
        self._history[-1] = _Snapshot(self._t, self._q, self._v, self._b, self._P, self._k)
        return UpdateResult(True, "", d2, y)

    # ----------------------------------------------------------------------------- output
    def estimate(self) -> Estimate:
        """The current estimate (call predict_to first for a given time)."""
        n = self.n_q
        self._materialize()  # then t is _t, and q, v, b, P are computed (the attributes)
        t = self._t
        age = t - self.t_last_measurement if self.initialized else math.inf
        return Estimate(
            t_s=t,
            q=self._q.copy(),
            v=self._v.copy(),
            covariance=self._P[: 2 * n, : 2 * n].copy(),
            measurement_age_s=age,
            stale=(not self.initialized) or age > self.cfg.stale_after_s,
            input_fresh=self._input_fresh,
            disturbance=self._b.copy() if self.with_b else np.zeros(0),
            force_scale=self._k,
            force_scale_sigma=math.sqrt(float(self._P[self._ik, self._ik])) if self.with_k else 0.0,
        )

    @property
    def disturbance(self) -> np.ndarray:
        """Estimated unmodelled acceleration b (n_q), zeros without the disturbance state."""
        return self.b.copy()
