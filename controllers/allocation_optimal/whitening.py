"""Whitening of J (3 rows, full rank: the fast path) and the ellipsoid starting guess.
"""

from __future__ import annotations

import math

import numpy as np


def _whiten3(J: np.ndarray, A: np.ndarray) -> tuple[np.ndarray, list[float]] | None:
    """M = L^-1 D J, a = L^-1 D A with D the row normalisation and L L^T = D J J^T D.

    M has orthonormal rows. None if J is rank deficient or not well conditioned (pivot of the
    unit-diagonal Gram matrix <= 1e-4, i.e. cond(D J) >~ 100: squaring the condition number
    would cost accuracy),
    which the SVD path handles.
    """
    (r0, g01, g02), (_, r1, g12), (_, _, r2) = (J @ J.T).tolist()
    if not (r0 > 0.0 and r1 > 0.0 and r2 > 0.0 and math.isfinite(r0 + r1 + r2)):
        return None
    s0, s1, s2 = 1.0 / math.sqrt(r0), 1.0 / math.sqrt(r1), 1.0 / math.sqrt(r2)
    g01, g02, g12 = g01 * s0 * s1, g02 * s0 * s2, g12 * s1 * s2  # Gram of D J (unit diagonal)
    l10 = g01
    l20 = g02
    d1 = 1.0 - l10 * l10
    if not d1 > 1e-4:
        return None
    l11 = math.sqrt(d1)
    l21 = (g12 - l20 * l10) / l11
    d2 = 1.0 - l20 * l20 - l21 * l21
    if not d2 > 1e-4:
        return None
    l22 = math.sqrt(d2)
    i11 = 1.0 / l11
    i22 = 1.0 / l22
    i10 = -l10 / l11
    i21 = -l21 * i11 / l22
    i20 = -(l20 + l21 * i10) / l22
    # W = L^-1 D, M = W J
    w10, w11 = i10 * s0, i11 * s1
    w20, w21, w22 = i20 * s0, i21 * s1, i22 * s2
    M = np.array([[s0, 0.0, 0.0], [w10, w11, 0.0], [w20, w21, w22]]) @ J
    A0, A1, A2 = A.tolist()
    a = [s0 * A0, w10 * A0 + w11 * A1, w20 * A0 + w21 * A1 + w22 * A2]
    if not math.isfinite(a[0] + a[1] + a[2]):
        return None
    return M, a


def _ellipsoid_guess3(
    M: np.ndarray, a: list[float], lo: np.ndarray, hi: np.ndarray, span: np.ndarray
) -> tuple[list[float], float, np.ndarray]:
    """Fit an ellipsoid to the zonotope (centre, second moments, width along a), intersect
    the ray s a with it: returns (outward normal y with y.a = 1, exit s, ahat M)."""
    a0, a1, a2 = a
    an = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    h0, h1, h2 = a0 / an, a1 / an, a2 / an
    along = np.array([h0, h1, h2]) @ M
    w = 0.5 * span
    c0, c1, c2 = (M @ (0.5 * (hi + lo))).tolist()
    (p00, p01, p02), (_, p11, p12), (_, _, p22) = ((M * (w * w)) @ M.T).tolist()
    zeta = float(np.abs(along) @ w)
    quad = (
        h0 * (p00 * h0 + p01 * h1 + p02 * h2)
        + h1 * (p01 * h0 + p11 * h1 + p12 * h2)
        + h2 * (p02 * h0 + p12 * h1 + p22 * h2)
    )
    fallback = ([a0 / (an * an), a1 / (an * an), a2 / (an * an)], 0.0, along)
    if not (zeta > 0.0 and quad > 0.0):
        return fallback
    # Q = (kappa P)^-1 by cofactors (P symmetric positive definite).
    m00 = p11 * p22 - p12 * p12
    m01 = p02 * p12 - p01 * p22
    m02 = p01 * p12 - p02 * p11
    m11 = p00 * p22 - p02 * p02
    m12 = p01 * p02 - p00 * p12
    m22 = p00 * p11 - p01 * p01
    det = p00 * m00 + p01 * m01 + p02 * m02
    if not det > 0.0:
        return fallback
    f = quad / (zeta * zeta * det)
    q00, q01, q02, q11, q12, q22 = m00 * f, m01 * f, m02 * f, m11 * f, m12 * f, m22 * f
    Qa0 = q00 * a0 + q01 * a1 + q02 * a2
    Qa1 = q01 * a0 + q11 * a1 + q12 * a2
    Qa2 = q02 * a0 + q12 * a1 + q22 * a2
    Qc0 = q00 * c0 + q01 * c1 + q02 * c2
    Qc1 = q01 * c0 + q11 * c1 + q12 * c2
    Qc2 = q02 * c0 + q12 * c1 + q22 * c2
    aQa = a0 * Qa0 + a1 * Qa1 + a2 * Qa2
    aQc = a0 * Qc0 + a1 * Qc1 + a2 * Qc2
    cQc = c0 * Qc0 + c1 * Qc1 + c2 * Qc2
    disc = aQc * aQc - aQa * (cQc - 1.0)
    s = (aQc + math.sqrt(disc)) / aQa if disc > 0.0 else aQc / aQa
    y0, y1, y2 = s * Qa0 - Qc0, s * Qa1 - Qc1, s * Qa2 - Qc2
    ya = y0 * a0 + y1 * a1 + y2 * a2
    if not ya > 0.0:
        return fallback
    return [y0 / ya, y1 / ya, y2 / ya], s, along
