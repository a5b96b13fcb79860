"""Trajectory.sample's float fast path (cached segment + bisection) is bit-identical to the
plain array formulation (np.searchsorted, array arithmetic), in any sampling order."""

from __future__ import annotations

import numpy as np

from fpr_model.description import load_description
from fpr_model.trajectory import _rotate_left, blend, load_trajectory


def _reference_sample(tr, t):
    """The array formulation sample() had before the fast path (same segment data)."""
    k = int(np.searchsorted(tr._times, t, side="right")) - 1
    k = min(max(k, 0), len(tr._segments) - 1)
    seg = tr._segments[k]
    T = seg.t1 - seg.t0
    s, ds, dds = blend((t - seg.t0) / T, tr.degree)
    ds /= T
    dds /= T * T
    q = np.concatenate(
        [seg.p0 + s * seg.dp, _rotate_left(seg.axis, s * seg.angle, seg.h0), seg.j0 + s * seg.dj]
    )
    v = np.concatenate([ds * seg.dp, ds * seg.phi, ds * seg.dj])
    dv = np.concatenate([dds * seg.dp, dds * seg.phi, dds * seg.dj])
    return q, v, dv


def test_fast_sample_is_bit_identical_in_any_order():
    tr = load_trajectory("table2", joint_names=load_description("3dsr").joint_names)
    rng = np.random.default_rng(11)
    wp = tr.waypoint_times_s
    times = np.concatenate(
        [
            np.linspace(-5.0, 85.0, 2001),  # forwards, including before/after the table
            rng.uniform(-1.0, 81.0, 500),  # random jumps: the cached segment is wrong often
            wp,
            np.nextafter(wp, -np.inf),
            np.nextafter(wp, np.inf),
            np.linspace(80.0, 0.0, 301),  # backwards
        ]
    )
    for t in times:
        got = tr.sample(float(t))
        want = _reference_sample(tr, float(t))
        for g, w in zip((got.q, got.v, got.dv), want, strict=True):
            assert g.shape == w.shape and g.dtype == np.float64
            np.testing.assert_array_equal(g, w)
