"""The filter's covariance algebra compiled (numba), one call per prediction sub-step and one per
correction (kalman.py; issue 32). Pure numpy/numba, no rclpy.

In the flight graph the estimator shares two CPUs with the simulator and the other nodes, which
empty the caches between its steps: each distinct numpy call then costs its dispatch code's
refill, several times its arithmetic (benchmarks/results/estimator_step_flights.md). The ~20
numpy and LAPACK calls of the covariance prediction and the Joseph-form correction are one
compiled function each here; the arithmetic is filterpy's predict/update as kalman.py writes it
out for H = [I 0 0], equal to it to rounding (test_kalman_fast.py compares with filterpy).

Signatures are explicit: compiled (or loaded from numba's cache) at import, never inside a
flight's step; arguments must be C-contiguous float64 arrays (a wrong type raises TypeError).
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: correct_covariance's status: accepted, S not positive definite, outside the gate, non-finite
ACCEPTED, NOT_POSITIVE_DEFINITE, OUTSIDE_GATE, NOT_FINITE = 0, 1, 2, 3

_M = "float64[:, ::1]"
_V = "float64[::1]"


@numba.njit(f"{_M}({_M}, {_M}, {_M})", cache=True, nogil=True)
def predict_covariance(P, F, Q):  # noqa: N803 - the filter's usual names
    """F P F^T + Q (dim x dim), the products over F's non-zero entries only: the kinematic F
    is the identity plus a few dt blocks (process_model.py), ~3 entries a row of 27."""
    d = P.shape[0]
    cols = np.empty((d, d), np.int64)
    cnt = np.zeros(d, np.int64)
    for i in range(d):
        c = 0
        for k in range(d):
            if F[i, k] != 0.0:
                cols[i, c] = k
                c += 1
        cnt[i] = c
    FP = np.zeros((d, d))
    for i in range(d):
        for m in range(cnt[i]):
            k = cols[i, m]
            f = F[i, k]
            for j in range(d):
                FP[i, j] += f * P[k, j]
    out = np.empty((d, d))
    for i in range(d):
        for j in range(d):
            s = 0.0
            for m in range(cnt[j]):
                k = cols[j, m]
                s += FP[i, k] * F[j, k]
            out[i, j] = s + Q[i, j]
    return out


@numba.njit(f"Tuple((int64, float64, {_V}, {_M}))({_M}, {_M}, {_V}, float64)", cache=True)
def correct_covariance(P, R, y, gate_d2):  # noqa: N803
    """The update with H = [I 0 0] (n = y.size measured coordinates of dim): S = P[:n, :n] + R
    (its upper triangle, as LAPACK's dposv), Cholesky; S^-1 [y, P[:n, :]] gives the squared
    Mahalanobis distance d2 = y^T S^-1 y and the gain K = P H^T S^-1; then dx = K y and the
    Joseph form (I - K H) P (I - K H)^T + K R K^T as A - (A[:, :n] - K R) K^T with
    A = P - K P[:n, :], symmetrised. Returns (status, d2, dx, P_new); dx and P_new are empty
    unless status is ACCEPTED (d2 is NaN when S is not positive definite)."""
    n = y.size
    d = P.shape[0]
    none_v, none_m = np.empty(0), np.empty((0, 0))
    L = np.zeros((n, n))  # S = L L^T
    for j in range(n):
        s = P[j, j] + R[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return NOT_POSITIVE_DEFINITE, math.nan, none_v, none_m
        ljj = math.sqrt(s)
        L[j, j] = ljj
        for i in range(j + 1, n):
            s = P[j, i] + R[j, i]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / ljj
    # X = S^-1 [y, P[:n, :]] by the two triangular solves, column by column
    X = np.empty((n, d + 1))
    for c in range(d + 1):
        for i in range(n):
            s = y[i] if c == 0 else P[i, c - 1]
            for k in range(i):
                s -= L[i, k] * X[k, c]
            X[i, c] = s / L[i, i]
        for i in range(n - 1, -1, -1):
            s = X[i, c]
            for k in range(i + 1, n):
                s -= L[k, i] * X[k, c]
            X[i, c] = s / L[i, i]
    d2 = 0.0
    for i in range(n):
        d2 += y[i] * X[i, 0]
    if not d2 <= gate_d2:
        return OUTSIDE_GATE, d2, none_v, none_m
    # K[i, r] = X[r, 1 + i]
    dx = np.zeros(d)
    A = np.empty((d, d))
    B = np.empty((d, n))
    for i in range(d):
        s = 0.0
        for r in range(n):
            s += X[r, 1 + i] * y[r]
        dx[i] = s
        for j in range(d):
            s = P[i, j]
            for r in range(n):
                s -= X[r, 1 + i] * P[r, j]
            A[i, j] = s
        for c in range(n):
            s = 0.0
            for r in range(n):
                s += X[r, 1 + i] * R[r, c]
            B[i, c] = A[i, c] - s
    Pj = np.empty((d, d))
    total = 0.0
    for i in range(d):
        total += dx[i]
        for j in range(d):
            s = 0.0
            for c in range(n):
                s += B[i, c] * X[c, 1 + j]
            Pj[i, j] = A[i, j] - s
            total += Pj[i, j]
    if not math.isfinite(total):  # one reduction: a NaN or Inf anywhere
        return NOT_FINITE, d2, none_v, none_m
    out = np.empty((d, d))
    for i in range(d):
        for j in range(d):
            out[i, j] = 0.5 * (Pj[i, j] + Pj[j, i])
    return ACCEPTED, d2, dx, out
