"""The Kalman filter's configuration (fpr_estimator.kalman): noise densities, measurement
sigmas, the input model, the gate and the history, with their validation; and the mapping
from the estimator node's parameters (degrees where the node takes degrees)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass
from typing import Any

#: FilterConfig.input_lag_mode's values
INPUT_LAG_MODES = ("vector", "direction")


@dataclass
class FilterConfig:
    """Noise and behaviour parameters (SI units; *_density are continuous spectral densities,
    the standard deviation of the rate per sqrt(Hz))."""

    model_based: bool = True
    #: white acceleration on v_q: linear [m/s^2/sqrt(Hz)], angular and joints [rad/s^2/sqrt(Hz)]
    #: Defaults chosen on fpr_sim's paper profile (gusts 0.5 N, +-10 % masses, CoM offsets, motor
    #: lag; in the closed loop, benchmarks/bench_tracking.py), where the unmodelled acceleration is
    #: ~0.4 m/s^2 and ~0.8 rad/s^2 rms and moves fast. The disturbance density is the closed
    #: loop's choice with the controller's compensation (0.7 followed b faster but noisier, and
    #: the cancelled noise became position error: docs/controller.md).
    #: The model plant (a near-constant mass error only) prefers ~100x smaller densities.
    accel_density_linear: float = 0.02
    #: The angular and joint densities are 0.05 (0.15 before the force-shaped b below was the
    #: default): b now takes up what a force on the drones does to them.
    accel_density_angular: float = 0.05
    accel_density_joint: float = 0.05
    #: random walk of the disturbance acceleration b [(m|rad)/s^3/sqrt(Hz)], the same on every
    #: coordinate (isotropic in the paper's coordinates); 0: b only as disturbance_force_density
    #: shapes it (0.25 was the default before that)
    disturbance_density: float = 0.0
    #: random walk of unmodelled forces on the drones [N/s/sqrt(Hz)], world frame, each drone
    #: alike (gusts, propeller wash, a thrust error): it enters b through G = M^-1 J^T at the
    #: current configuration (eq. 23), so b's process noise is (disturbance_density^2 I +
    #: disturbance_force_density^2 G G^T) dt and b moves the way a force on the drones moves
    #: the robot (orientation and legs coupled), not every coordinate independently. b exists
    #: when either density is > 0. With the controller's compensation it tracks the paper
    #: profile's Table 2 flight at roll ~1.1 deg where the isotropic b (0.25) gave 2.2, and it
    #: is within a few per cent of the best linear estimator of the profile's gusts
    #: (benchmarks/bench_estimator_floor.py; history: benchmarks/results/estimator_history.md).
    disturbance_force_density: float = 0.5
    #: random walk of the force effectiveness kappa [1/s/sqrt(Hz)], 0 disables kappa (= 1)
    force_scale_density: float = 0.0
    #: initial kappa uncertainty (1 sigma) and the interval kappa is kept in
    sigma_force_scale0: float = 0.1
    force_scale_min: float = 0.5
    force_scale_max: float = 1.5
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
    #: first-order lag [s] between a commanded drone force and the one the drone applies (its
    #: autopilot turns the thrust vector with ~1/MC_ROLL_P = 0.15 s; 0.12 tracks better on the
    #: paper profile, docs/estimator.md); 0: applied as commanded (thrust_lag_s too)
    input_lag_s: float = 0.12
    #: what input_lag_s lags: "vector" (each drone's whole force, magnitude included) or
    #: "direction" (the thrust magnitude |f_i| applied at once, only its direction f_i / |f_i|
    #: lagged). A multicopter sets its collective thrust through its motors (time constant a few
    #: ms) but turns its thrust axis with its attitude loop (~1 / MC_ROLL_P): the paper's drones
    #: (section 5.2, attitude + thrust set-points to PX4) apply the magnitude at once and tilt
    #: towards the commanded direction. "vector" stays the default: with "direction" some
    #: paper-profile runs lose the estimate at lift-off (benchmarks/results/input_lag_mode.md)
    input_lag_mode: str = "vector"
    #: "direction" only: first-order lag [s] of the thrust magnitude (the motors' spin-up, 30 ms
    #: in fpr_sim's paper profile; 0: at once; none when input_lag_s is 0). "vector" lags the
    #: magnitude with input_lag_s, so a value > 0 is refused there
    thrust_lag_s: float = 0.0
    #: innovation gate: chi-square probability; after this many consecutive rejections the
    #: filter re-initialises from the measurement (it was the filter that was wrong)
    gate_probability: float = 0.9999
    gate_max_consecutive: int = 40
    #: estimate flagged stale when the last accepted measurement is older than this [s]
    stale_after_s: float = 0.1
    #: "kinematic" (F without the model's state derivatives) or "numerical"
    transition: str = "kinematic"
    #: per-joint values of the joint group's noise, by joint coordinate name:
    #: "leg1_u_a: accel_density=0.1 sigma_deg=0.5" (fpr_estimator.noise); checked against the
    #: robot's joints when the filter is built
    joint_overrides: str = ""

    def validate(self) -> None:
        """ValueError naming the first setting out of its range."""
        for name in DENSITY_FIELDS:
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name}: must be finite and >= 0, got {v}")
        for name in POSITIVE_FIELDS:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name}: must be finite and > 0, got {v}")
        if not (math.isfinite(self.input_lag_s) and self.input_lag_s >= 0.0):
            raise ValueError(f"input_lag_s: must be finite and >= 0, got {self.input_lag_s}")
        if not 0.0 < self.force_scale_min < 1.0 < self.force_scale_max < 10.0:
            raise ValueError(
                "force_scale_min/max: need 0 < min < 1 < max < 10, got "
                f"{self.force_scale_min}, {self.force_scale_max}"
            )
        if not 0.5 < self.gate_probability < 1.0:
            raise ValueError(f"gate_probability: must be in (0.5, 1), got {self.gate_probability}")
        if self.gate_max_consecutive < 1:
            raise ValueError("gate_max_consecutive: must be >= 1")
        if self.input_lag_mode not in INPUT_LAG_MODES:
            raise ValueError(
                f"input_lag_mode: one of {' | '.join(INPUT_LAG_MODES)}, got {self.input_lag_mode!r}"
            )
        if not (math.isfinite(self.thrust_lag_s) and self.thrust_lag_s >= 0.0):
            raise ValueError(f"thrust_lag_s: must be finite and >= 0, got {self.thrust_lag_s}")
        if self.thrust_lag_s > 0.0 and self.input_lag_mode != "direction":
            raise ValueError(
                "thrust_lag_s: only with input_lag_mode direction (vector lags the magnitude "
                f"with input_lag_s), got {self.thrust_lag_s} with {self.input_lag_mode!r}"
            )
        if self.transition not in ("kinematic", "numerical"):
            raise ValueError(f"transition: 'kinematic' or 'numerical', got {self.transition!r}")


_FIELD_NAMES = tuple(f.name for f in dataclasses.fields(FilterConfig))
#: the noise densities (every field named *_density*): finite and >= 0 (0: that noise off)
DENSITY_FIELDS = tuple(n for n in _FIELD_NAMES if "_density" in n)
#: the sigmas (every field named sigma_*) and the times: finite and > 0
POSITIVE_FIELDS = tuple(n for n in _FIELD_NAMES if n.startswith("sigma_")) + (
    "max_dt_s",
    "history_s",
    "input_timeout_s",
    "stale_after_s",
)

#: the estimator's parameters given in degrees (fpr_estimator node, its params file), and the
#: FilterConfig field [rad] each one sets
DEGREE_PARAMETERS = {
    "sigma_rotation_deg": "sigma_rotation_rad",
    "sigma_joint_deg": "sigma_joint_rad",
}


def filter_config_from_parameters(
    params: Mapping[str, Any], ignore: Collection[str] = ()
) -> FilterConfig:
    """FilterConfig from parameter values named as the estimator node declares them: its fields,
    and DEGREE_PARAMETERS in degrees. Fields not given keep FilterConfig's defaults; a name that
    is neither (and not in `ignore`) is a ValueError naming it. Validated."""
    names = {f.name for f in dataclasses.fields(FilterConfig)}
    fields: dict[str, Any] = {}
    for k, v in params.items():
        if k in names:
            fields[k] = v
        elif k in DEGREE_PARAMETERS:
            fields[DEGREE_PARAMETERS[k]] = math.radians(v)
        elif k not in ignore:
            raise ValueError(f"estimator parameter {k!r}: not a FilterConfig setting")
    cfg = FilterConfig(**fields)
    cfg.validate()
    return cfg


#: every parameter name filter_config_from_parameters takes
CONFIG_PARAMETERS = frozenset(
    {f.name for f in dataclasses.fields(FilterConfig)} | set(DEGREE_PARAMETERS)
)
