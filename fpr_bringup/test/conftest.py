"""Fixtures shared by this package's tests (the sources are loaded by the root conftest.py)."""

import math
from typing import Any

import pytest

# --- shared helpers ----------------------------------------------------------------------


def assert_fields_equal(expected: Any, got: Any, path: str = "") -> None:
    """Compare an rclpy message with a decoded object (mcap-ros2-support or rosbags) field by
    field, recursively; floats exactly (CDR keeps them bit for bit)."""
    fields = getattr(type(expected), "get_fields_and_field_types", None)
    if fields is not None:
        for name in expected.get_fields_and_field_types():
            assert hasattr(got, name), f"{path}.{name} missing in decoded {type(got)}"
            assert_fields_equal(getattr(expected, name), getattr(got, name), f"{path}.{name}")
        return
    if isinstance(expected, bool | int):
        assert got == expected, f"{path}: {got!r} != {expected!r}"
        return
    if isinstance(expected, float):
        assert (math.isnan(expected) and math.isnan(got)) or got == expected, (
            f"{path}: {got!r} != {expected!r}"
        )
        return
    if isinstance(expected, str):
        assert got == expected, f"{path}: {got!r} != {expected!r}"
        return
    exp_list, got_list = list(expected), list(got)
    assert len(got_list) == len(exp_list), f"{path}: length {len(got_list)} != {len(exp_list)}"
    for i, (e, g) in enumerate(zip(exp_list, got_list, strict=True)):
        assert_fields_equal(e, g, f"{path}[{i}]")


@pytest.fixture()
def fields_equal():
    return assert_fields_equal
