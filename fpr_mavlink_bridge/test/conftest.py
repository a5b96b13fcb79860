"""Fixtures shared by this package's tests (the sources are loaded by the root conftest.py)."""

import os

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
