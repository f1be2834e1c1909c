"""Discretisation of linear time-invariant models (pure numpy, small matrices)."""

from __future__ import annotations

import numpy as np


def expm_small(a: np.ndarray, terms: int = 24) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (for small, well-scaled
    matrices such as A*dt of a few-state filter; exact to rounding for ||A dt|| << 1)."""
    norm = np.abs(a).sum(axis=1).max() if a.size else 0.0
    k = max(0, int(np.ceil(np.log2(norm))) + 1) if norm > 0.5 else 0
    a_s = a / (2.0 ** k)
    result = np.eye(a.shape[0])
    term = np.eye(a.shape[0])
    for i in range(1, terms):
        term = term @ a_s / i
        result = result + term
    for _ in range(k):
        result = result @ result
    return result


def discretize(a: np.ndarray, b: np.ndarray, g: np.ndarray, qc: np.ndarray, dt_s: float) -> tuple:
    """Exact zero-order-hold discretisation of x_dot = A x + B u + G n, E[n n^T] = Qc delta(t).

    Returns (F, Bd, Qd) with F = exp(A dt), Bd = int_0^dt exp(A s) ds B and
    Qd = int_0^dt exp(A s) G Qc G^T exp(A s)^T ds (Van Loan's method).

    Van Loan's block matrix holds -A, so a stable fast mode (the ground model's -1/0.02 s) over a long
    interval overflows: exp(50 * 20 s). A long interval is therefore done as a short one doubled:
    F(2h) = F(h)^2, Bd(2h) = Bd(h) + F(h) Bd(h), Qd(2h) = Qd(h) + F(h) Qd(h) F(h)^T, all exact.
    """
    norm = np.abs(a).sum(axis=1).max() if a.size else 0.0
    doublings = max(0, int(np.ceil(np.log2(norm * dt_s / 4.0)))) if norm * dt_s > 4.0 else 0
    f, bd, qd = _van_loan(a, b, g, qc, dt_s / 2.0 ** doublings)
    for _ in range(doublings):
        f, bd, qd = f @ f, bd + f @ bd, qd + f @ qd @ f.T
    return f, bd, 0.5 * (qd + qd.T)


def _van_loan(a: np.ndarray, b: np.ndarray, g: np.ndarray, qc: np.ndarray, dt_s: float) -> tuple:
    """:func:`discretize` for an interval short against A's modes (||A|| dt <= 4)."""
    n = a.shape[0]
    m = b.shape[1]
    big = np.zeros((n + m, n + m))
    big[:n, :n] = a
    big[:n, n:] = b
    e = expm_small(big * dt_s)
    f = e[:n, :n]
    bd = e[:n, n:]
    vl = np.zeros((2 * n, 2 * n))
    vl[:n, :n] = -a
    vl[:n, n:] = g @ qc @ g.T
    vl[n:, n:] = a.T
    ev = expm_small(vl * dt_s)
    qd = f @ ev[:n, n:]
    return f, bd, 0.5 * (qd + qd.T)
