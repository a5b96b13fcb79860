"""Make the tests exercise this package's sources, not a possibly stale copy under install/.

pytest's importlib mode names these test modules `fpr_bringup.test.*`, which turns the
package's top directory into a namespace package `fpr_bringup` that hides the real one.
Load the real package from the source tree instead, keeping the top directory on its path so
that `fpr_bringup.test` still resolves; child processes get the sources via PYTHONPATH.
"""

import importlib.util
import math
import os
import sys
from pathlib import Path
from typing import Any

import pytest

_PKG_ROOT = Path(__file__).resolve().parents[1]
_SRC_PKG = _PKG_ROOT / "fpr_bringup"

_mod = sys.modules.get("fpr_bringup")
if _mod is None or getattr(_mod, "__file__", None) is None:
    _spec = importlib.util.spec_from_file_location(
        "fpr_bringup",
        _SRC_PKG / "__init__.py",
        submodule_search_locations=[str(_SRC_PKG), str(_PKG_ROOT)],
    )
    _mod = importlib.util.module_from_spec(_spec)
    sys.modules["fpr_bringup"] = _mod
    _spec.loader.exec_module(_mod)
    os.environ["PYTHONPATH"] = os.pathsep.join(
        p for p in (str(_PKG_ROOT), os.environ.get("PYTHONPATH", "")) if p
    )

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
