"""The passive joint types of a leg's chain, in one registry (`JOINT_TYPES`). No rclpy.

Each type is a sequence of one-axis coordinates (fpr_model chains them as Pinocchio's unaligned
revolute or prismatic joints, fpr_sim as MuJoCo hinges or slides, in that order), so a type is
its number of coordinates, whether they are translations, the suffixes of their names, and
where its axes come from: `axis` (one), `axes` (a list, pairwise not parallel), or fixed axes
of the joint's own frame. The description (fpr_model.description), the model
(fpr_model.model), the MJCF builder (fpr_sim.mjcf) and the generic manoeuvre read it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class JointType:
    """One joint type: `dofs` coordinates [rad, or m when `linear`], named
    <joint name><suffix>; axes from the description's `axis`/`axes`, or `fixed_axes`."""

    name: str
    dofs: int
    linear: bool = False
    suffixes: tuple[str, ...] = ("",)
    fixed_axes: tuple[tuple[float, float, float], ...] | None = None

    @property
    def unit(self) -> str:
        return "m" if self.linear else "rad"


JOINT_TYPES: dict[str, JointType] = {
    t.name: t
    for t in (
        JointType("revolute", 1),
        JointType("prismatic", 1, linear=True),
        # about axes[0], then axes[1] (rotated by the first)
        JointType("universal", 2, suffixes=("_a", "_b")),
        # z, y, x of its own frame in that order; singular at a middle angle of +-90 deg
        JointType(
            "spherical",
            3,
            suffixes=("_z", "_y", "_x"),
            fixed_axes=((0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)),
        ),
    )
}

#: coordinates per joint type
JOINT_DOFS = {name: t.dofs for name, t in JOINT_TYPES.items()}


def fixed_axes(jtype: JointType) -> tuple[np.ndarray, ...]:
    """A type's fixed axes as unit vectors (arrays)."""
    assert jtype.fixed_axes is not None
    return tuple(np.array(a, dtype=float) for a in jtype.fixed_axes)
