"""Make the tests exercise this package's sources, not a possibly stale copy under install/.

pytest's importlib mode names these test modules `fpr_controller.test.*`, which turns the
package's top directory into a namespace package `fpr_controller` that hides the real one.
Load the real package from the source tree instead, keeping the top directory on its path so
that `fpr_controller.test` still resolves; child processes get the sources via PYTHONPATH.
"""

import importlib.util
import os
import sys
from pathlib import Path

import pytest

_PKG_ROOT = Path(__file__).resolve().parents[1]
_SRC_PKG = _PKG_ROOT / "fpr_controller"

_mod = sys.modules.get("fpr_controller")
if _mod is None or getattr(_mod, "__file__", None) is None:
    _spec = importlib.util.spec_from_file_location(
        "fpr_controller",
        _SRC_PKG / "__init__.py",
        submodule_search_locations=[str(_SRC_PKG), str(_PKG_ROOT)],
    )
    _mod = importlib.util.module_from_spec(_spec)
    sys.modules["fpr_controller"] = _mod
    _spec.loader.exec_module(_mod)
    os.environ["PYTHONPATH"] = os.pathsep.join(
        p for p in (str(_PKG_ROOT), os.environ.get("PYTHONPATH", "")) if p
    )


# ------------------------------------------------------------------ shared fixtures
# (imports inside: the package must be the source tree's, set up above, before they run)
@pytest.fixture(scope="module")
def model():
    """The paper's 3-DSR (config/robots/3dsr.yaml)."""
    from fpr_model.description import load_description
    from fpr_model.model import FprModel

    return FprModel(load_description("3dsr"))


@pytest.fixture(scope="module")
def table2(model):
    """The paper's Table 2 trajectory for that robot's joints."""
    from fpr_model.trajectory import load_trajectory

    return load_trajectory("table2", joint_names=model.joint_names)
