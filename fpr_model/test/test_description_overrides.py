"""A robot's own per-joint overrides travel with its description (`controller:` and
`estimator:` blocks): this robot's joints and the consumers' keys, checked strictly."""

from __future__ import annotations

import copy

import pytest
import yaml

from fpr_common.joint_overrides import CONTROLLER_KEYS, ESTIMATOR_KEYS
from fpr_model.description import DescriptionError, load_description, parse_description


def _with(block: str, overrides) -> dict:
    raw = copy.deepcopy(load_description("3dsr").raw)
    raw[block] = {"joint_overrides": overrides}
    return raw


def test_the_blocks_parse_into_the_description():
    raw = _with("controller", {"leg2_rev": {"kp": 21, "kd": 6.5}})
    raw["estimator"] = {"joint_overrides": {"leg1_rev": {"sigma_deg": 0.5}}}
    d = parse_description(raw, "x.yaml")
    assert d.controller_joint_overrides == {"leg2_rev": {"kp": 21.0, "kd": 6.5}}
    assert d.estimator_joint_overrides == {"leg1_rev": {"sigma_deg": 0.5}}
    # absent blocks: no overrides
    plain = load_description("3dsr")
    assert plain.controller_joint_overrides == plain.estimator_joint_overrides == {}


@pytest.mark.parametrize(
    "block, overrides, path, detail",
    [
        # a joint of another robot (the 6dus's) is refused on this one, with its closest
        ("controller", {"leg1_u_a": {"kp": 30}}, "controller.joint_overrides.leg1_u_a", "leg1_rev"),
        ("controller", {"leg2_rev": {"kpp": 1}}, "controller.joint_overrides.leg2_rev.kpp", "'kp'"),
        (
            "estimator",
            {"leg2_rev": {"kp": 1}},
            "estimator.joint_overrides.leg2_rev.kp",
            "sigma_deg",
        ),
        (
            "estimator",
            {"leg2_rev": {"accel_densty": 1}},
            "estimator.joint_overrides.leg2_rev.accel_densty",
            "'accel_density'",
        ),
        (
            "controller",
            {"leg2_rev": {"kp": "fast"}},
            "controller.joint_overrides.leg2_rev.kp",
            "expected a number",
        ),
        (
            "controller",
            {"leg2_rev": {"kp": float("nan")}},
            "controller.joint_overrides.leg2_rev.kp",
            "must be finite",
        ),
        (
            "controller",
            {"leg2_rev": 20},
            "controller.joint_overrides.leg2_rev",
            "expected a mapping",
        ),
        ("controller", [1, 2], "controller.joint_overrides", "expected a mapping"),
    ],
)
def test_unknown_joints_and_keys_are_refused_with_file_path_and_closest(
    block, overrides, path, detail
):
    with pytest.raises(DescriptionError) as err:
        parse_description(_with(block, overrides), "x.yaml")
    msg = str(err.value)
    assert msg.startswith(f"x.yaml: {path}: "), msg
    assert detail in msg, msg


def test_an_unknown_key_in_the_block_itself_is_refused():
    raw = copy.deepcopy(load_description("3dsr").raw)
    raw["controller"] = {"joint_overide": {}}
    with pytest.raises(
        DescriptionError,
        match=r"^x\.yaml: controller\.joint_overide: unknown key "
        r"\(did you mean 'joint_overrides'",
    ):
        parse_description(raw, "x.yaml")


def test_a_file_names_itself(tmp_path):
    raw = _with("controller", {"leg3_rv": {"ki": 3}})
    path = tmp_path / "my_robot.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(
        DescriptionError,
        match=rf"^{path}: controller\.joint_overrides\.leg3_rv: unknown joint coordinate "
        r"\(did you mean 'leg3_rev'",
    ):
        load_description(path)


def test_the_keys_are_the_consumers_keys():
    # one source of truth: the controller's per-coordinate parameters, the estimator's keys
    from fpr_controller import gains
    from fpr_estimator import noise

    assert CONTROLLER_KEYS == gains.PER_COORDINATE
    assert ESTIMATOR_KEYS == tuple(noise.JOINT_KEYS)
