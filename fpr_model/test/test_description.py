"""Robot description loader: the shipped robots load, bad descriptions name their problem."""

from __future__ import annotations

import copy

import pytest

from fpr_model.description import DescriptionError, load_description, parse_description
from fpr_model.model import FprModel


def test_shipped_robots_load_with_expected_sizes():
    for name, n, n_q in [("3dsr", 3, 9), ("4dsr", 4, 10), ("6dus", 6, 18)]:
        d = load_description(name)
        assert (d.n_drones, d.n_q) == (n, n_q)
        FprModel(d)  # rank(J) = n_q at the nominal pose, else it raises


def test_prototype_numbers_from_section_5_1():
    d = load_description("3dsr")
    assert d.platform.mass_kg == 0.185
    for leg in d.legs:
        assert leg.chain[0].body.mass_kg == 0.139
        assert leg.chain[0].body.length_m == 0.99
        assert leg.drone.mass_kg == 1.05
        assert leg.drone.max_thrust_n == 18.0
        assert abs(float((leg.mount_position_m**2).sum()) ** 0.5 - 0.127) < 1e-12


def _raw():
    return copy.deepcopy(load_description("3dsr").raw)


@pytest.mark.parametrize(
    "mutate, expected",
    [
        (lambda r: r["platform"].pop("mass_kg"), "platform.mass_kg: missing"),
        (lambda r: r["platform"].__setitem__("mass_kg", -1.0), "platform.mass_kg: must be > 0"),
        (
            lambda r: r["platform"].__setitem__("inertia_kg_m2", {"ixx": 1, "iyy": 1, "izz": -1}),
            "positive definite",
        ),
        (
            lambda r: r["defaults"]["leg"]["chain"][0]["joint"].__setitem__("type", "hinge"),
            "unknown joint type 'hinge'",
        ),
        (
            lambda r: r["defaults"]["leg"]["drone"].__setitem__("max_thrust_n", "lots"),
            "max_thrust_n: expected a number",
        ),
        (lambda r: r.__setitem__("legs", r["legs"][:2]), "under-actuated"),
        (lambda r: r["legs"][1].__setitem__("name", "leg1"), "used twice"),
    ],
)
def test_bad_descriptions_name_the_problem(mutate, expected):
    raw = _raw()
    mutate(raw)
    with pytest.raises(DescriptionError, match=expected):
        parse_description(raw)


def test_rank_deficient_robot_is_rejected():
    # 6dus with every leg in its radial plane: the legs' axial forces all meet the platform axis,
    # so its yaw is uncontrollable and rank(J) < n_q
    raw = copy.deepcopy(load_description("6dus").raw)
    raw["nominal"]["joint_positions_deg"] = [0, -50] * 6
    with pytest.raises(DescriptionError, match="rank deficient"):
        FprModel(parse_description(raw))


def test_not_a_mapping_and_missing_file():
    with pytest.raises(DescriptionError):
        parse_description([1, 2, 3])
    with pytest.raises(FileNotFoundError):
        load_description("no_such_robot")
