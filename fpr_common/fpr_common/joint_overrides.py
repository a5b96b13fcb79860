"""Per-joint overrides of per-group parameters, given as one string so that one parameter file
serves every robot: "leg2_rev: kp=20 kd=6; leg3_rev: ki=12" (the controller's gains,
fpr_controller.gains) or "leg1_u_a: accel_density=0.1" (the estimator's noise,
fpr_estimator.noise). Joint coordinate names and keys are checked: an unknown one is refused
with the closest valid one. A robot's own overrides live in its description's `controller:` and
`estimator:` blocks (fpr_model.description) with the same keys. Pure Python.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Sequence

#: the keys a joint override may set: the controller's per-coordinate parameters
#: (fpr_controller.gains) and the estimator's joint noise (fpr_estimator.noise)
CONTROLLER_KEYS = ("kp", "kd", "ki", "integral_limit", "disturbance_compensation")
ESTIMATOR_KEYS = ("accel_density", "cv_accel_density", "sigma_deg")


class JointOverrideError(ValueError):
    """An override string is malformed; the message names the parameter, joint and key."""


def _hint(name: str, valid: Sequence[str]) -> str:
    close = difflib.get_close_matches(name, list(valid), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def parse_joint_overrides(
    text: str,
    joint_names: Sequence[str],
    keys: Sequence[str],
    parameter: str = "joint_overrides",
) -> dict[str, dict[str, float]]:
    """ "leg2_rev: kp=20 kd=6; leg3_rev: ki=12" -> {leg2_rev: {kp: 20, kd: 6}, ...}.

    joint_names: the robot's joint coordinate names; keys: the parameters an entry may set;
    parameter: the parameter's name, for the messages."""
    out: dict[str, dict[str, float]] = {}
    example = f"{joint_names[0] if joint_names else 'leg2_rev'}: {keys[0]}=..."
    for entry in filter(None, (e.strip() for e in str(text).split(";"))):
        name, sep, rest = entry.partition(":")
        name = name.strip()
        if not sep or not rest.strip():
            raise JointOverrideError(
                f"{parameter}: {entry!r} is not 'JOINT: key=value ...' (e.g. '{example}')"
            )
        if name not in joint_names:
            raise JointOverrideError(
                f"{parameter}: unknown joint {name!r}{_hint(name, joint_names)}; the robot's "
                f"joints: {', '.join(joint_names)}"
            )
        for item in rest.split():
            key, eq, value = item.partition("=")
            if key not in keys:
                raise JointOverrideError(
                    f"{parameter}: {name}: unknown parameter {key!r}{_hint(key, keys)}; valid: "
                    f"{', '.join(keys)}"
                )
            try:
                x = float(value) if eq else math.nan
            except ValueError:
                x = math.nan
            if not math.isfinite(x):
                raise JointOverrideError(f"{parameter}: {name}: {item!r} needs a finite number")
            out.setdefault(name, {})[key] = x
    return out


def merge_overrides(
    *layers: dict[str, dict[str, float]],
    joint_names: Sequence[str],
    keys: Sequence[str],
    parameter: str = "joint_overrides",
) -> dict[str, dict[str, float]]:
    """Per joint and key, the last layer that sets it wins (e.g. the robot description's
    overrides, then the node parameter's). Every layer's joints and keys are checked (a
    description's are at its parse already; a mapping built elsewhere is not trusted)."""
    out: dict[str, dict[str, float]] = {}
    for layer in layers:
        for joint, values in (layer or {}).items():
            if joint not in joint_names:
                raise JointOverrideError(
                    f"{parameter}: unknown joint {joint!r}{_hint(joint, joint_names)}"
                )
            for key, v in values.items():
                if key not in keys:
                    raise JointOverrideError(
                        f"{parameter}: {joint}: unknown parameter {key!r}{_hint(key, keys)}"
                    )
                if not math.isfinite(float(v)):
                    raise JointOverrideError(f"{parameter}: {joint}: {key} needs a finite number")
            out.setdefault(joint, {}).update(values)
    return out
