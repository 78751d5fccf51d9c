"""The one Levenberg–Marquardt driver of the kernels (plane needs none; cylinder, sphere, cone and torus use it).

For the few-parameter, many-point geometric fits here, solving the small normal equations JᵀJ with Marquardt's
diagonal scaling is several times faster than scipy's MINPACK wrapper (whose per-call and QR costs dominate) and
reaches the same minimum (``tests/test_circles.py`` checks a cost ≤ MINPACK's on the cylinder).
"""

from __future__ import annotations

import numpy as np


def levenberg_marquardt(residuals_and_jacobian, x0: np.ndarray, max_iter: int = 100, xtol: float = 1e-10,
                        ftol: float = 1e-12) -> np.ndarray:
    """Minimise ½|r(x)|² by Levenberg–Marquardt (Marquardt's diagonal scaling) on the normal equations JᵀJ.

    Parameters
    ----------
    residuals_and_jacobian : callable
        ``f(x) -> (r, J)``: residuals (M,) and Jacobian (M, P) at ``x``.
    x0 : (P,) array_like
        First guess.
    max_iter : int
        Accepted steps at most.
    xtol, ftol : float
        Stop when a step changes x by less than ``xtol·|x|`` or the cost by less than ``ftol·cost``.

    Returns
    -------
    (P,) ndarray
        The minimiser (the last accepted x when the damping diverges or the system is singular: never raises).

    >>> t = np.linspace(0, 1, 20); y = 2.0 * np.exp(-3.0 * t)
    >>> def rj(x):
    ...     e = np.exp(-x[1] * t)
    ...     return x[0] * e - y, np.column_stack([e, -x[0] * t * e])
    >>> np.round(levenberg_marquardt(rj, [1.0, 1.0]), 9).tolist()
    [2.0, 3.0]
    """
    x = np.asarray(x0, dtype=np.float64).copy()
    r, jac = residuals_and_jacobian(x)
    cost = float(r @ r)
    lam = 1e-3
    for _ in range(max_iter):
        jtj, g = jac.T @ jac, jac.T @ r
        damping = np.diag(np.maximum(np.diag(jtj), 1e-300))
        while True:
            try:
                step = np.linalg.solve(jtj + lam * damping, -g)
            except np.linalg.LinAlgError:
                return x
            if not np.all(np.isfinite(step)):
                return x
            if np.linalg.norm(step) <= xtol * (np.linalg.norm(x) + xtol):
                return x + step  # converged: the step no longer changes x (its cost is within rounding)
            r_new, jac_new = residuals_and_jacobian(x + step)
            cost_new = float(r_new @ r_new)
            if np.isfinite(cost_new) and cost_new <= cost:
                break
            lam *= 10.0
            if lam > 1e10:
                return x
        x, r, jac = x + step, r_new, jac_new
        if cost - cost_new <= ftol * cost:
            return x
        cost, lam = cost_new, max(lam / 10.0, 1e-12)
    return x


def numeric_jacobian(residual, x: np.ndarray) -> np.ndarray:
    """Central-difference Jacobian (M, P) of ``residual(x)`` with steps ``1e-6·max(1, |xᵢ|)``.

    >>> numeric_jacobian(lambda x: np.array([x[0] ** 2, x[0] * x[1]]), np.array([1.0, 2.0])).round(6).tolist()
    [[2.0, 0.0], [2.0, 1.0]]
    """
    x = np.asarray(x, dtype=np.float64)
    cols = []
    for i in range(len(x)):
        h = 1e-6 * max(1.0, abs(x[i]))
        dx = np.zeros_like(x)
        dx[i] = h
        cols.append((residual(x + dx) - residual(x - dx)) / (2 * h))
    return np.column_stack(cols)


def solve(residual, x0: np.ndarray, max_iter: int = 40) -> np.ndarray:
    """:func:`levenberg_marquardt` on ``residual(x)`` with a central-difference Jacobian.

    >>> float(np.round(solve(lambda x: np.array([x[0] - 3.0, 2 * (x[0] - 3.0)]), [0.0])[0], 9))
    3.0
    """
    x0 = np.asarray(x0, dtype=np.float64)

    def residuals_and_jacobian(x):
        return residual(x), numeric_jacobian(residual, x)

    return levenberg_marquardt(residuals_and_jacobian, x0, max_iter=max_iter)
