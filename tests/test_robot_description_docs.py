"""docs/robot_description.md's key tables are the parser's schema: the keys it reads, the keys it
requires, the keys it defaults."""

from __future__ import annotations

import copy
import re
from pathlib import Path

import pytest

from fpr_common.joint_overrides import CONTROLLER_KEYS, ESTIMATOR_KEYS
from fpr_model.description import DescriptionError, keys_read, load_description, parse_description

DOC = Path(__file__).resolve().parents[1] / "docs" / "robot_description.md"
REQUIRED = {"yes", "polar form", "cartesian form", "revolute, prismatic", "universal"}


def _rows() -> dict[str, str]:
    rows = {}
    for line in DOC.read_text().splitlines():
        m = re.match(r"^\| `([^`]+)` \| [^|]* \| ([^|]*) \|", line)
        if m:
            rows[m.group(1)] = m.group(2).strip()
    return rows


def _flat(robot: str) -> dict:
    """The robot's description with `defaults` merged into each leg, so that every key has one
    place to delete it from."""
    raw = copy.deepcopy(load_description(robot).raw)
    base = raw.pop("defaults")["leg"]

    def merge(b, o):
        out = copy.deepcopy(b)
        for k, v in o.items():
            out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
        return out

    raw["legs"] = [merge(base, leg) for leg in raw["legs"]]
    return raw


def _cartesian(raw: dict) -> dict:
    raw = copy.deepcopy(raw)
    desc = parse_description(raw)
    for leg, spec in zip(raw["legs"], desc.legs, strict=True):
        az = float(leg["mount"]["azimuth_deg"])
        leg["mount"] = {"position_m": spec.mount_position_m.tolist(), "rpy_deg": [0, 0, az]}
    return raw


def _with_overrides(raw: dict) -> dict:
    """The 3-DSR with its own joint overrides: every key of both blocks, on leg1_rev."""
    raw = copy.deepcopy(raw)
    raw["controller"] = {"joint_overrides": {"leg1_rev": dict.fromkeys(CONTROLLER_KEYS, 0.5)}}
    raw["estimator"] = {"joint_overrides": {"leg1_rev": dict.fromkeys(ESTIMATOR_KEYS, 0.5)}}
    return raw


def _normalise(key: str) -> str:
    return re.sub(r"^.*\.inertia_kg_m2\.", "*.inertia_kg_m2.", key)


def test_the_tables_list_exactly_the_keys_the_parser_reads():
    read = set()
    for robot in ("3dsr", "4dsr", "6dus"):
        read |= keys_read(load_description(robot).raw)
    read |= keys_read(_cartesian(_flat("3dsr")))
    read |= keys_read(_with_overrides(_flat("3dsr")))
    read = {_normalise(k) for k in read}
    rows = set(_rows())
    assert rows - read == set(), "documented keys the parser does not read"
    assert read - rows == set(), "keys the parser reads that the docs do not list"


def _instance(key: str) -> tuple[dict, list]:
    raw = _flat("6dus") if key.endswith(".axes") else _flat("3dsr")
    if key.startswith("legs[].mount.") and key.split(".")[-1] in ("position_m", "rpy_deg"):
        raw = _cartesian(raw)
    if key.split(".")[0] in ("controller", "estimator"):
        raw = _with_overrides(raw)
        key = key.replace("<joint>", "leg1_rev")
    key = key.replace("*.inertia_kg_m2", "platform.inertia_kg_m2")
    path: list = []
    for part in key.split("."):
        name, *idx = part.split("[")
        path.append(name)
        path.extend(0 for _ in idx)
    return raw, path


@pytest.mark.parametrize("key, required", sorted(_rows().items()))
def test_required_and_optional_keys_are_as_documented(key, required):
    raw, path = _instance(key)
    node = raw
    for p in path[:-1]:
        node = node.get(p, {}) if isinstance(node, dict) else node[p]
    if path[-1] not in node:
        # absent from the shipped robot, which parses: optional, as documented
        assert required.startswith("no"), (key, required)
        parse_description(raw, "x.yaml")
        return
    del node[path[-1]]
    if required in REQUIRED:
        instance = ".".join(str(p) for p in path).replace(".0", "[0]")
        with pytest.raises(DescriptionError, match=rf"^x\.yaml: {re.escape(instance)}: missing"):
            parse_description(raw, "x.yaml")
    elif "last body" in required:
        # the 3-DSR's only body is its last: without a length it is refused, as documented
        with pytest.raises(DescriptionError, match="the last body needs a length"):
            parse_description(raw, "x.yaml")
    else:
        assert required.startswith("no"), (key, required)
        parse_description(raw, "x.yaml")
