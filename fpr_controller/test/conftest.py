"""Fixtures shared by this package's tests (the sources are loaded by the root conftest.py)."""

import pytest


# ------------------------------------------------------------------ shared fixtures
# (imports inside: the packages must be the source trees', set up by the root conftest.py)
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


@pytest.fixture
def ctx():
    """An rclpy context of the test's own, shut down after it."""
    import rclpy

    c = rclpy.Context()
    rclpy.init(context=c)
    yield c
    rclpy.try_shutdown(context=c)
