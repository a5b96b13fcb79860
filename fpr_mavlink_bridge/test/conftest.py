"""Make the tests exercise this package's sources, not a possibly stale copy under install/.

pytest's importlib mode names these test modules `fpr_mavlink_bridge.test.*`, which turns the
package's top directory into a namespace package `fpr_mavlink_bridge` that hides the real one.
Load the real package from the source tree instead, keeping the top directory on its path so
that `fpr_mavlink_bridge.test` still resolves; child processes get the sources via PYTHONPATH.
"""

import importlib.util
import os
import sys
from pathlib import Path

_PKG_ROOT = Path(__file__).resolve().parents[1]
_SRC_PKG = _PKG_ROOT / "fpr_mavlink_bridge"

_mod = sys.modules.get("fpr_mavlink_bridge")
if _mod is None or getattr(_mod, "__file__", None) is None:
    _spec = importlib.util.spec_from_file_location(
        "fpr_mavlink_bridge",
        _SRC_PKG / "__init__.py",
        submodule_search_locations=[str(_SRC_PKG), str(_PKG_ROOT)],
    )
    _mod = importlib.util.module_from_spec(_spec)
    sys.modules["fpr_mavlink_bridge"] = _mod
    _spec.loader.exec_module(_mod)
    os.environ["PYTHONPATH"] = os.pathsep.join(
        p for p in (str(_PKG_ROOT), os.environ.get("PYTHONPATH", "")) if p
    )
os.environ.setdefault("MAVLINK20", "1")


# --- real PX4 SITL (marker px4_sitl) -------------------------------------------------------------
import pytest  # noqa: E402


@pytest.fixture(scope="session")
def px4_root(tmp_path_factory):
    """The unpacked PX4 SITL (bin/px4, etc/), or the test is skipped saying why."""
    from fpr_mavlink_bridge.test.px4_sitl import find_px4, unpack

    source, where = find_px4()
    if source is None:
        pytest.skip(f"skipped: no PX4 SITL ({where}); build it with PX4's `make px4_sitl_default`")
    return unpack(source, tmp_path_factory.mktemp("px4_sitl"))


@pytest.fixture
def px4(px4_root, tmp_path):
    """Start PX4 instances for this test (px4.start(count, params)); all stopped at its end."""
    from fpr_mavlink_bridge.test.px4_sitl import Px4Launcher

    launcher = Px4Launcher(px4_root, tmp_path)
    try:
        yield launcher
    finally:
        launcher.stop_all()
