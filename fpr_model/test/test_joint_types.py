"""The joint-type registry (fpr_model.joint_types) is what the description, the model and the
MJCF builder read."""

from __future__ import annotations

import numpy as np

from fpr_model.description import load_description
from fpr_model.joint_types import JOINT_DOFS, JOINT_TYPES, fixed_axes


def test_every_type_names_each_of_its_coordinates_and_fixed_axes_are_unit():
    assert sorted(JOINT_TYPES) == ["prismatic", "revolute", "spherical", "universal"]
    for name, t in JOINT_TYPES.items():
        assert t.name == name and JOINT_DOFS[name] == t.dofs
        assert len(t.suffixes) == t.dofs and len(set(t.suffixes)) == t.dofs
        assert t.unit == ("m" if name == "prismatic" else "rad")
        if t.fixed_axes is not None:
            axes = fixed_axes(t)
            assert len(axes) == t.dofs
            np.testing.assert_allclose([a @ a for a in axes], 1.0)


def test_a_robots_joints_take_their_coordinates_from_the_registry():
    desc = load_description("6dus")
    seen = set()
    for leg in desc.legs:
        for el in leg.chain:
            kind = JOINT_TYPES[el.joint.type]
            seen.add(kind.name)
            assert el.joint.kind is kind and el.joint.linear == kind.linear
            assert el.joint.coordinate_names == [el.joint.name + s for s in kind.suffixes]
            assert len(el.joint.axes) == kind.dofs
    assert seen  # the robot has joints
    assert desc.n_q == 6 + sum(JOINT_TYPES[el.joint.type].dofs for g in desc.legs for el in g.chain)
