"""The controller's settings: gains (eq. 28, section 5.3) and the safety and law options. No rclpy.

Shared by every law (fpr_controller.laws) and the supervisor (fpr_controller.supervisor).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


class ConfigurationError(ValueError):
    """A controller setting is invalid; the message names it."""


@dataclass(frozen=True)
class Gains:
    """Diagonal gains (n_q each): K_p [1/s^2], K_d [1/s], K_i [1/s^3] (eq. 28, section 5.3)."""

    kp: np.ndarray
    kd: np.ndarray
    ki: np.ndarray


def setting_vector(name: str, value, n: int) -> np.ndarray:
    """`value` as n finite floats (a scalar is broadcast); the error names the setting."""
    a = np.atleast_1d(np.asarray(value, dtype=float))
    if a.shape == (1,):
        a = np.full(n, float(a[0]))
    if a.shape != (n,):
        raise ConfigurationError(f"{name}: expected 1 or {n} values, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise ConfigurationError(f"{name}: values must be finite, got {a.tolist()}")
    return a


def make_gains(n_q: int, kp=7.0, kd=5.0, ki=1.75) -> Gains:
    """Validated gains; scalars are broadcast. K_p, K_d > 0, K_i >= 0 and K_i < K_p K_d
    elementwise (the PID computed-torque convergence condition of section 5.3)."""
    kp_ = setting_vector("kp", kp, n_q)
    kd_ = setting_vector("kd", kd, n_q)
    ki_ = setting_vector("ki", ki, n_q)
    for name, a in (("kp", kp_), ("kd", kd_)):
        bad = np.flatnonzero(a <= 0.0)
        if bad.size:
            raise ConfigurationError(f"{name}[{bad[0]}] = {a[bad[0]]}: gains must be > 0")
    bad = np.flatnonzero(ki_ < 0.0)
    if bad.size:
        raise ConfigurationError(f"ki[{bad[0]}] = {ki_[bad[0]]}: must be >= 0")
    bad = np.flatnonzero(ki_ >= kp_ * kd_)
    if bad.size:
        k = int(bad[0])
        raise ConfigurationError(
            f"ki[{k}] = {ki_[k]} violates K_i < K_p K_d (kp[{k}] * kd[{k}] = "
            f"{kp_[k] * kd_[k]}): the PID computed-torque loop would not converge"
        )
    return Gains(kp_, kd_, ki_)


@dataclass
class ControllerConfig:
    """Controller settings (node parameters map 1:1). Times [s], speeds [m/s]."""

    gains: Gains
    integral_limit: np.ndarray  # clamp of each integral state (units of e_q times s)
    hold_after_s: float = 0.1
    descend_after_s: float = 1.0
    descent_speed_m_s: float = 0.3
    descent_accel_m_s2: float = 0.5
    ground_z_m: float | None = None  # platform z on the ground; None: the trajectory's start z
    max_cond: float = 1.0e4
    heading_offset_rad: float = 0.0  # X-quad: arms at +-45/+-135 deg of the leg
    idle_output: str = "min_thrust"
    cond_refresh_steps: int = 200  # exact cond(J) (SVD) for diagnostics every this many steps
    # block 3 lead on the force direction z_i [s] (0: off) and its derivative filter [s]: see
    # _lead_forces; 1 / MC_ROLL_P (0.15 s) undoes PX4's first-order attitude lag
    attitude_lead_s: float = 0.0
    attitude_lead_filter_s: float = 0.02
    # weight W of the estimator's disturbance acceleration b subtracted from alpha_dv (one per
    # coordinate of v_q, in [0, 1]; None or zeros: off) and the clamp of each W b component
    # [m/s^2 | rad/s^2]
    disturbance_compensation: np.ndarray | None = None
    disturbance_limit: float = 5.0

    def validate(self, n_q: int) -> None:
        self.integral_limit = setting_vector("integral_limit", self.integral_limit, n_q)
        if self.disturbance_compensation is None:
            self.disturbance_compensation = np.zeros(n_q)
        self.disturbance_compensation = setting_vector(
            "disturbance_compensation", self.disturbance_compensation, n_q
        )
        w = self.disturbance_compensation
        if not (np.all(np.isfinite(w)) and np.all(w >= 0.0) and np.all(w <= 1.0)):
            raise ConfigurationError(f"disturbance_compensation: must be in [0, 1], got {w}")
        if not (math.isfinite(self.disturbance_limit) and self.disturbance_limit >= 0.0):
            raise ConfigurationError(
                f"disturbance_limit: must be finite and >= 0, got {self.disturbance_limit}"
            )
        if np.any(self.integral_limit < 0.0):
            raise ConfigurationError("integral_limit: must be >= 0")
        for name in ("hold_after_s", "descend_after_s", "descent_speed_m_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ConfigurationError(f"{name}: must be finite and > 0, got {v}")
        if not (math.isfinite(self.descent_accel_m_s2) and 0.0 < self.descent_accel_m_s2 < 5.0):
            raise ConfigurationError(
                f"descent_accel_m_s2: must be in (0, 5) m/s^2, got {self.descent_accel_m_s2}"
            )
        if not (self.max_cond > 1.0):
            raise ConfigurationError(f"max_cond: must be > 1, got {self.max_cond}")
        if isinstance(self.cond_refresh_steps, bool) or not (
            isinstance(self.cond_refresh_steps, int) and 1 <= self.cond_refresh_steps <= 100000
        ):
            raise ConfigurationError(
                f"cond_refresh_steps: must be an integer in [1, 100000], "
                f"got {self.cond_refresh_steps!r}"
            )
        for name in ("attitude_lead_s", "attitude_lead_filter_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ConfigurationError(f"{name}: must be in [0, 1] s, got {v}")
        if self.idle_output not in ("min_thrust", "hover", "hold"):
            raise ConfigurationError(
                f"idle_output: {self.idle_output!r} is not one of 'min_thrust', 'hover', 'hold'"
            )


def default_config(n_q: int, **over) -> ControllerConfig:
    """The paper's gains (P 7.0, D 5.0, I 1.75 on every coordinate) and our safety defaults."""
    cfg = ControllerConfig(gains=make_gains(n_q), integral_limit=np.full(n_q, 0.3))
    for k, v in over.items():
        setattr(cfg, k, v)
    cfg.validate(n_q)
    return cfg
