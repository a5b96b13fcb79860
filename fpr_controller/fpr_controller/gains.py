"""Per-coordinate controller parameters given per coordinate group, so that one controller.yaml
serves every robot (docs/controller.md, "Gains per coordinate group").

The cascade's per-coordinate parameters (K_p, K_d, K_i of eq. 28, the integral clamp, the
disturbance-compensation weight W) act on the n_q coordinates of v_q: the platform position
[x, y, z], the platform orientation [rot x, rot y, rot z] (world frame) and the joint
coordinates in the description's order. Each is given per group:

    kp_position: [23.5]          # 1 value, or 3 (x, y, z)
    kp_orientation: [45.0]       # 1 value, or 3 (rot x, y, z)
    kp_joints: [23.0]            # 1 value for every joint (or one per joint coordinate)
    joint_overrides: "leg2_rev: kp=20 kd=6; leg3_rev: ki=12"   # by joint coordinate name

A robot's own overrides travel with it, in its description (`controller.joint_overrides`,
fpr_model.description): they apply over the groups, and the node's `joint_overrides` over
them. A joint named in neither takes its group's value. Names and keys are checked: an unknown
joint or parameter is refused with the closest valid one.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping, Sequence

import numpy as np

from fpr_common import joint_overrides
from fpr_common.joint_overrides import JointOverrideError
from fpr_common.joint_overrides import merge_overrides as _merge

GROUPS = ("position", "orientation", "joints")
PER_COORDINATE = joint_overrides.CONTROLLER_KEYS

#: the paper's law (section 5.3: P 7, D 5, I 1.75 on every coordinate), no compensation
PAPER_DEFAULTS = {
    "kp": 7.0,
    "kd": 5.0,
    "ki": 1.75,
    "integral_limit": 0.3,
    "disturbance_compensation": 0.0,
}

UNITS = {
    "kp": "[1/s^2]",
    "kd": "[1/s]",
    "ki": "[1/s^3]",
    "integral_limit": "[e_q units x s]",
    "disturbance_compensation": "[0..1]",
}


class GainError(ValueError):
    """A per-group parameter is invalid; the message names the parameter."""


def parameter_name(param: str, group: str) -> str:
    """The node parameter holding `param` for `group`, e.g. kp_orientation."""
    return f"{param}_{group}"


def parameter_names() -> list[str]:
    return [parameter_name(p, g) for p in PER_COORDINATE for g in GROUPS]


def _values(name: str, raw, sizes: tuple[int, ...]) -> np.ndarray:
    a = np.atleast_1d(np.asarray(raw, dtype=float))
    if a.ndim != 1 or a.size not in sizes:
        want = " or ".join(str(s) for s in sizes)
        raise GainError(f"{name}: expected {want} values, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise GainError(f"{name}: values must be finite, got {a.tolist()}")
    return a


def parse_joint_overrides(text: str, joint_names: Sequence[str]) -> dict[str, dict[str, float]]:
    """ "leg2_rev: kp=20 kd=6; leg3_rev: ki=12" -> {leg2_rev: {kp: 20, kd: 6}, ...}
    (fpr_common.joint_overrides, the keys PER_COORDINATE)."""
    try:
        return joint_overrides.parse_joint_overrides(text, joint_names, PER_COORDINATE)
    except joint_overrides.JointOverrideError as exc:
        raise GainError(str(exc)) from None


def resolve(
    joint_names: Sequence[str],
    values: Mapping[str, Sequence[float] | float],
    joint_overrides: str = "",
    robot_overrides: Mapping[str, Mapping[str, float]] | None = None,
) -> dict[str, np.ndarray]:
    """The n_q vector of each per-coordinate parameter, [position(3), orientation(3), joints].

    values: {parameter_name(param, group): 1 or 3 values (position, orientation), 1 or
    n_joints (joints)}; a missing entry takes PAPER_DEFAULTS. A key that is not a group
    parameter is refused. robot_overrides: the description's controller_joint_overrides
    (checked by its parser), over the groups; joint_overrides (the node parameter) over them."""
    n_j = len(joint_names)
    unknown = set(values) - set(parameter_names())
    if unknown:
        key = sorted(unknown)[0]
        close = difflib.get_close_matches(key, parameter_names(), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise GainError(f"{key}: not a per-group parameter{hint}")
    try:
        overrides = _merge(
            robot_overrides or {},
            parse_joint_overrides(joint_overrides, joint_names),
            joint_names=joint_names,
            keys=PER_COORDINATE,
            parameter="controller.joint_overrides",
        )
    except JointOverrideError as exc:
        raise GainError(str(exc)) from None
    out: dict[str, np.ndarray] = {}
    for p in PER_COORDINATE:
        parts = []
        for g, sizes, n in (("position", (1, 3), 3), ("orientation", (1, 3), 3)):
            name = parameter_name(p, g)
            a = _values(name, values.get(name, PAPER_DEFAULTS[p]), sizes)
            parts.append(np.broadcast_to(a, (n,)).copy())
        name = parameter_name(p, "joints")
        a = _values(name, values.get(name, PAPER_DEFAULTS[p]), (1, n_j) if n_j > 1 else (1,))
        joints = np.broadcast_to(a, (n_j,)).copy()
        for k, jn in enumerate(joint_names):
            if p in overrides.get(jn, {}):
                joints[k] = overrides[jn][p]
        parts.append(joints)
        out[p] = np.concatenate(parts)
    return out


def coordinate_labels(joint_names: Sequence[str]) -> list[str]:
    """Names of the n_q coordinates of v_q, in order (for messages and tables)."""
    return ["x", "y", "z", "rot_x", "rot_y", "rot_z", *joint_names]
