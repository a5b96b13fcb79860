"""The estimator's per-coordinate noise, resolved for a robot from per-group values and
overrides by joint name, so that one estimator.yaml serves every robot (docs/estimator.md,
"Noise per coordinate group").

The Kalman filter's noise acts on the n_q coordinates of v_q: the platform position [x, y, z],
the platform orientation [rot x, y, z] and the joint coordinates in the description's order.
Each noise parameter is given per group (FilterConfig, the node's parameters):

    accel_density_linear / _angular / _joint        white acceleration, model-based prediction
    cv_accel_density_linear / _angular / _joint     the same without a force input
    sigma_position_m / sigma_rotation_deg / sigma_joint_deg   measurement noise (1 sigma) when
                                                    a configuration carries no covariance
    joint_overrides: "leg1_u_a: accel_density=0.1 sigma_deg=0.5; leg2_u_b: cv_accel_density=2"

A joint coordinate not named in joint_overrides takes its group's value; an override key sets
the joint's value of that parameter in the joint group's unit (densities [rad/s^2/sqrt(Hz)],
sigma_deg [deg]). Names and keys are checked (fpr_common.joint_overrides). Pure numpy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from fpr_common.joint_overrides import (
    ESTIMATOR_KEYS,
    JointOverrideError,
    merge_overrides,
    parse_joint_overrides,
)

#: override key -> (FilterConfig field of the joint group, scale from the key's unit to it)
JOINT_KEYS: dict[str, tuple[str, float]] = {
    "accel_density": ("accel_density_joint", 1.0),
    "cv_accel_density": ("cv_accel_density_joint", 1.0),
    "sigma_deg": ("sigma_joint_rad", math.pi / 180.0),
}
assert tuple(JOINT_KEYS) == ESTIMATOR_KEYS  # the description's `estimator:` block accepts these


class NoiseSettings(Protocol):
    """The FilterConfig fields read here."""

    accel_density_linear: float
    accel_density_angular: float
    accel_density_joint: float
    cv_accel_density_linear: float
    cv_accel_density_angular: float
    cv_accel_density_joint: float
    sigma_position_m: float
    sigma_rotation_rad: float
    sigma_joint_rad: float
    joint_overrides: str


@dataclass(frozen=True)
class NoiseDiagonals:
    """Per-coordinate noise (n_q each): squared spectral densities of the white acceleration
    with and without a force input [(m|rad)^2/s^4/Hz], and the default measurement variance
    [m^2 | rad^2]."""

    accel_model: np.ndarray
    accel_cv: np.ndarray
    measurement_variance: np.ndarray


def _per_joint(cfg: NoiseSettings, field: str, joint_names: Sequence[str], over: dict) -> list:
    key = next(k for k, (f, _) in JOINT_KEYS.items() if f == field)
    group, scale = getattr(cfg, field), JOINT_KEYS[key][1]
    return [group if key not in over.get(j, {}) else over[j][key] * scale for j in joint_names]


def resolve(
    cfg: NoiseSettings, joint_names: Sequence[str], robot_overrides: dict | None = None
) -> NoiseDiagonals:
    """The n_q diagonals for a robot with these joint coordinate names; a malformed
    joint_overrides, or a negative density / non-positive sigma, is a ValueError naming it.
    robot_overrides: the description's estimator_joint_overrides, under cfg.joint_overrides."""
    over = merge_overrides(
        robot_overrides or {},
        parse_joint_overrides(
            cfg.joint_overrides, joint_names, list(JOINT_KEYS), parameter="joint_overrides"
        ),
        joint_names=joint_names,
        keys=ESTIMATOR_KEYS,
        parameter="estimator.joint_overrides",
    )
    for joint, values in over.items():
        for key, v in values.items():
            if v < 0.0 or (key == "sigma_deg" and v == 0.0):
                bound = "> 0" if key == "sigma_deg" else ">= 0"
                raise JointOverrideError(
                    f"joint_overrides: {joint}: {key} must be {bound} (the node parameter or "
                    "the robot description's estimator.joint_overrides)"
                )

    def joint(field: str) -> list[float]:
        return _per_joint(cfg, field, joint_names, over)

    c = cfg
    return NoiseDiagonals(
        accel_model=np.array(
            [c.accel_density_linear] * 3
            + [c.accel_density_angular] * 3
            + joint("accel_density_joint")
        )
        ** 2,
        accel_cv=np.array(
            [c.cv_accel_density_linear] * 3
            + [c.cv_accel_density_angular] * 3
            + joint("cv_accel_density_joint")
        )
        ** 2,
        measurement_variance=np.array(
            [c.sigma_position_m] * 3 + [c.sigma_rotation_rad] * 3 + joint("sigma_joint_rad")
        )
        ** 2,
    )
