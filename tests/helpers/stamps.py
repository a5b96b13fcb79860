"""Messages and diagnostics of a flight's bag, for the tests that inject into a flying graph
(tests/test_stamps.py, tests/test_strangers.py)."""

from __future__ import annotations

import copy

from tests.test_faults import _stamp


def shifted(msg, dt_s: float | None = None, sec: int | None = None):
    """A copy of msg whose header stamp is moved by dt_s [s], or set to `sec` whole seconds."""
    m = copy.deepcopy(msg)
    if sec is not None:
        m.header.stamp.sec, m.header.stamp.nanosec = sec, 0
    else:
        t = _stamp(m.header.stamp) + dt_s
        m.header.stamp.sec = int(t // 1)
        m.header.stamp.nanosec = int(round((t % 1.0) * 1e9)) % 10**9
    return m


def diagnostics(bag, name_part: str) -> list[dict[str, str]]:
    """Every /diagnostics status in the bag whose name contains name_part, as dicts, in order."""
    return [
        {kv.key: kv.value for kv in st.values}
        for arr in bag("/diagnostics")
        for st in arr.status
        if name_part in st.name
    ]
