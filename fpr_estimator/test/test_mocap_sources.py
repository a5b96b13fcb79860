"""The MOCAP sources behind one interface (fpr_estimator.mocap_sources)."""

from fpr_estimator.mocap_sources import SOURCES, MocapSource


def test_every_source_is_registered_by_its_parameter_value_with_the_interface():
    assert list(SOURCES) == ["pose_topics", "frame_topic", "qtm"]
    assert {"counts", "error", "stop"} <= set(vars(MocapSource))
    for name, cls in SOURCES.items():
        assert cls.name == name
        for m in ("counts", "error", "stop"):
            assert callable(getattr(cls, m)), (name, m)
