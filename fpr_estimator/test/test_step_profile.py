"""fpr_estimator.step_profile: the per-section timer of the filter's step (FPR_ESTIMATOR_PROFILE)
times every section it wraps, changes no result, and writes its summary and rows."""

from __future__ import annotations

import json

import numpy as np

from fpr_estimator import step_profile
from fpr_estimator.kalman import FprKalmanFilter
from fpr_model.description import load_description
from fpr_model.model import FprModel

MODEL = FprModel(load_description("3dsr"))


def _run(kf, prof=None, steps=30):
    q = MODEL.nominal_configuration()
    f = np.tile([0.0, 0.0, 20.0], MODEL.n)
    out = []
    for i in range(steps):
        t = 0.005 * i
        kf.set_input(t, f)
        if prof:
            prof.begin()
        kf.update(t, q + 1e-4 * np.sin(i) * (np.arange(q.size) == 0))
        kf.predict_to(t + 0.005)
        out.append(kf.estimate().v)
        if prof:
            prof.end(1e-4, 1e-4)
    return np.array(out)


def test_profile_times_each_section_and_changes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv(step_profile.ENV, str(tmp_path / "p.json"))
    prof = step_profile.from_environment()
    kf = FprKalmanFilter(MODEL)
    prof.attach(kf)
    v = _run(kf, prof)
    np.testing.assert_array_equal(v, _run(FprKalmanFilter(MODEL)))  # bit for bit
    prof.write()
    data = json.loads((tmp_path / "p.json").read_text())
    s = data["summary"]
    assert s["steps"] == 30 == len(data["rows"])
    for name in step_profile.SECTIONS:
        assert s[f"calls_per_step_{name}"] > 0.9, name
        assert s[name]["median_us"] > 0.0, name
    assert s["cpu"]["median_us"] == 100.0  # the node's own figure, as given


def test_no_profile_without_the_variable(monkeypatch):
    monkeypatch.delenv(step_profile.ENV, raising=False)
    assert step_profile.from_environment() is None
