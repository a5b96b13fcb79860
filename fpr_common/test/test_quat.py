"""The one quaternion product (fpr_common.quat) against rotation matrices, written here from
the definition, with non-identity quaternions."""

from __future__ import annotations

import math
import random

from fpr_common.quat import hamilton_xyzw


def _unit(rng: random.Random) -> tuple[float, float, float, float]:
    v = [rng.gauss(0.0, 1.0) for _ in range(4)]
    n = math.sqrt(sum(c * c for c in v))
    return tuple(c / n for c in v)


def _matrix(q) -> list[list[float]]:
    x, y, z, w = q
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]


def _matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def test_the_product_composes_rotations_b_first_then_a():
    rng = random.Random(3)
    for _ in range(50):
        a, b = _unit(rng), _unit(rng)
        got = _matrix(hamilton_xyzw(a, b))
        want = _matmul(_matrix(a), _matrix(b))
        for i in range(3):
            for j in range(3):
                assert abs(got[i][j] - want[i][j]) < 1e-12


def test_the_product_is_not_commutative_and_the_conjugate_inverts():
    a = (math.sin(0.3), 0.0, 0.0, math.cos(0.3))  # 0.6 rad about x
    b = (0.0, math.sin(0.4), 0.0, math.cos(0.4))  # 0.8 rad about y
    ab, ba = hamilton_xyzw(a, b), hamilton_xyzw(b, a)
    assert max(abs(p - q) for p, q in zip(ab, ba, strict=True)) > 0.1
    # i j = k: the textbook case, exact
    assert hamilton_xyzw((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0)) == (0.0, 0.0, 1.0, 0.0)
    inv = hamilton_xyzw(ab, (-ab[0], -ab[1], -ab[2], ab[3]))
    assert all(abs(p - q) < 1e-15 for p, q in zip(inv, (0.0, 0.0, 0.0, 1.0), strict=True))
