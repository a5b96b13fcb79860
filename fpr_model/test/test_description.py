"""Robot description loader: the shipped robots load, bad descriptions name their problem."""

from __future__ import annotations

import copy

import pytest

from fpr_model.description import (
    AXIS_NORM_TOLERANCE,
    DescriptionError,
    config_dir,
    load_description,
    parse_description,
)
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
    # the assumed inertias follow the formulas in 3dsr.yaml's comment (rounded to 5 digits)
    m, r, h = 0.185, 0.15, 0.01
    ip = d.platform.inertia_kg_m2
    assert ip[0, 0] == ip[1, 1] == pytest.approx(m * r**2 / 4 + m * h**2 / 12, rel=1e-4)
    assert ip[2, 2] == pytest.approx(m * r**2 / 2, rel=1e-4)
    link = d.legs[0].chain[0].body
    assert link.inertia_kg_m2[1, 1] == pytest.approx(0.139 * 0.99**2 / 12, rel=1e-4)
    assert link.inertia_kg_m2[0, 0] == pytest.approx(0.139 * 0.01**2 / 2, rel=1e-4)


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


def _error(raw, source="my_robot.yaml") -> str:
    with pytest.raises(DescriptionError) as info:
        parse_description(raw, source)
    return str(info.value)


@pytest.mark.parametrize(
    "mutate, path, closest",
    [
        # a typo must never change the physics silently
        (
            lambda r: r["platform"].__setitem__("com", r["platform"].pop("com_m")),
            "platform.com",
            "com_m",
        ),
        (lambda r: r.__setitem__("gravity", r.pop("gravity_m_s2")), "gravity", "gravity_m_s2"),
        (
            lambda r: r["defaults"]["leg"]["drone"].__setitem__("max_thrst_n", 3.0),
            "defaults.leg.drone.max_thrst_n",
            "max_thrust_n",
        ),
        (
            lambda r: r["legs"][2]["drone"].__setitem__("mas_kg", 1.0),
            "legs[2].drone.mas_kg",
            "mass_kg",
        ),
        (
            lambda r: r["defaults"]["leg"]["chain"][0].__setitem__("placement_rpy", [0, 0, 0]),
            "defaults.leg.chain[0].placement_rpy",
            "placement_rpy_deg",
        ),
        (
            lambda r: r["platform"]["inertia_kg_m2"].__setitem__("ixz_", 0.0),
            "platform.inertia_kg_m2.ixz_",
            "ixz",
        ),
        (
            lambda r: r["nominal"].__setitem__("joint_positions", [0, 0, 0]),
            "nominal.joint_positions",
            "joint_positions_deg",
        ),
    ],
)
def test_unknown_keys_are_refused_with_file_path_and_closest_key(mutate, path, closest):
    raw = _raw()
    mutate(raw)
    msg = _error(raw)
    assert msg.startswith(f"my_robot.yaml: {path}: unknown key"), msg
    assert f"did you mean {closest!r}" in msg


def test_unknown_keys_are_refused_in_a_file_too(tmp_path):
    text = (config_dir() / "robots" / "3dsr.yaml").read_text()
    p = tmp_path / "typo.yaml"
    p.write_text(
        text.replace("com_m: [0.0, 0.0, 0.0]\n  inertia", "com: [0.0, 0.0, 0.0]\n  inertia")
    )
    with pytest.raises(DescriptionError, match=rf"^{p}: platform\.com: unknown key"):
        load_description(p)


@pytest.mark.parametrize(
    "mutate, expected",
    [
        # the three paths the issue found wrong
        (
            lambda r: r["defaults"]["leg"]["chain"][0].__setitem__(
                "placement_rpy_deg", [0, "a", 0]
            ),
            "defaults.leg.chain[0].placement_rpy_deg[1]: expected a number",
        ),
        (
            lambda r: r["nominal"].__setitem__("platform_position_m", [0, 0]),
            "nominal.platform_position_m: expected a list of 3",
        ),
        (
            lambda r: r["nominal"].__setitem__("platform_rpy_deg", [0, 0]),
            "nominal.platform_rpy_deg: expected a list of 3",
        ),
        # an error inside `defaults` at its own path, one in a leg at the leg's
        (
            lambda r: r["defaults"]["leg"]["drone"].__setitem__("max_thrust_n", "lots"),
            "defaults.leg.drone.max_thrust_n: expected a number",
        ),
        (
            lambda r: r["legs"][1]["drone"].__setitem__("max_thrust_n", -2.0),
            "legs[1].drone.max_thrust_n: must be > 0",
        ),
        (
            lambda r: r["defaults"]["leg"]["chain"][0]["body"].__setitem__("length_m", 0.0),
            "defaults.leg.chain[0].body.length_m: the last body needs a length",
        ),
        (
            lambda r: r["legs"][2]["mount"].pop("azimuth_deg"),
            "legs[2].mount.azimuth_deg: missing required field",
        ),
        (
            lambda r: r["platform"].__setitem__("mass_kgg", r["platform"].pop("mass_kg")),
            "platform.mass_kg: missing required field (found 'mass_kgg': a typo?)",
        ),
        (
            lambda r: r["legs"][0]["mount"].__setitem__("position_m", [0.1, 0, 0]),
            "legs[0].mount: give either",
        ),
    ],
)
def test_error_paths_are_exact(mutate, expected):
    raw = _raw()
    mutate(raw)
    msg = _error(raw)
    assert msg.startswith(f"my_robot.yaml: {expected}"), msg


def test_non_unit_axis_is_refused_and_printing_rounding_is_not():
    raw = _raw()
    raw["defaults"]["leg"]["chain"][0]["joint"]["axis"] = [0.0, 2.0, 0.0]
    msg = _error(raw)
    assert "defaults.leg.chain[0].joint.axis: an axis must be a unit vector, got norm 2" in msg
    # 4 decimals of sqrt(1/2): within AXIS_NORM_TOLERANCE, accepted and normalised exactly
    raw["defaults"]["leg"]["chain"][0]["joint"]["axis"] = [0.0, 0.7071, 0.7071]
    d = parse_description(raw)
    axis = d.legs[0].chain[0].joint.axes[0]
    assert abs(float(axis @ axis) - 1.0) < 1e-15
    assert AXIS_NORM_TOLERANCE <= 1e-4
