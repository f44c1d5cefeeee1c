"""Paper II-C: Gaussian-weighted moving least squares smoothing, boundary-safe.

The smoothing surface is fitted on the working grid (voxel centroids, ``graph``) and every scan
point is projected on it:

* at each grid point c_i with normal n_i, its graph neighbours in the frame (e1, e2, n_i) are
  fitted by a quadratic height field z = a + b x + c y + d x^2 + e xy + f y^2 with Gaussian
  weights exp(-(x^2 + y^2) / 2 sigma^2) (the Gaussian filter of the paper; with a plane instead
  of the quadratic it would bias a curved shell by about sigma^2 / R);
* a scan point p in voxel i keeps its tangential coordinates (x, y) and gets z(x, y): it moves
  only along the normal, so the real rim does not shrink (the Gaussian filter's weakness that
  the paper answers with MLS on the boundary): at the boundary the fit is one-sided but the
  projection is still along n.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .boundary import tangent_basis


@dataclass(frozen=True, eq=False)
class LocalFits:
    """Quadratic height fields at the grid points: centre (G,3), frame e1/e2/n (G,3), coef (G,6),
    coordinate scale s (m): z = coef . [1, x/s, y/s, (x/s)^2, (x/s)(y/s), (y/s)^2]."""

    centre: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    n: np.ndarray
    coef: np.ndarray
    scale_m: float


# the basis [1, x, y, x^2, xy, y^2] as exponents (a, b) of x^a y^b
BASIS = ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2))


def fit_local_quadratics(C: np.ndarray, D: np.ndarray, valid: np.ndarray, normals: np.ndarray,
                         sigma_m: float) -> LocalFits:
    """Gaussian-weighted quadratic MLS fits at grid points C (G,3) from neighbour offsets D (G,k,3).

    The normal equations A coef = rhs of the weighted least squares in the basis
    [1, x, y, x^2, xy, y^2] are built from weighted moment sums (no batched small matrix
    products): A_ij = sum_k w x^(a_i+a_j) y^(b_i+b_j) needs the 15 moments m_ab (a + b <= 4),
    rhs_i = sum_k w z x^a_i y^b_i the 6 moments r_ab (a + b <= 2).
    """
    e1, e2 = tangent_basis(normals)
    s = 2.0 * sigma_m
    L = np.matmul(D, (np.stack([e1, e2, normals], 2) / s).astype(np.float32))    # (G,k,3) local coordinates / s
    x, y, z = (np.ascontiguousarray(L[..., i]) for i in range(3))
    w = np.where(valid, np.exp(np.float32(-0.5 * s * s / sigma_m ** 2) * (x * x + y * y)), np.float32(0))
    m, r = {}, {}
    wx = w                                                       # w x^a
    for a in range(5):
        t = wx                                                   # w x^a y^b
        for b in range(5 - a):
            m[a, b] = np.einsum("gk->g", t)
            if a + b <= 2:
                r[a, b] = np.einsum("gk->g", t * z)
            if a + b < 4:
                t = t * y
        if a < 4:
            wx = wx * x
    moments = list(m)
    pick = [[moments.index((ai + aj, bi + bj)) for aj, bj in BASIS] for ai, bi in BASIS]
    A = np.array([m[ab] for ab in moments], np.float64)[np.ravel(pick)].reshape(6, 6, -1).transpose(2, 0, 1)
    A += 1e-6 * np.eye(6)
    rhs = s * np.stack([r[ab] for ab in BASIS], 1).astype(np.float64)
    coef = np.linalg.solve(A, rhs[..., None])[..., 0]
    # too few neighbours for a quadratic: the weighted mean height (a plane)
    few = valid.sum(1) < 7
    coef[few] = 0.0
    coef[few, 0] = rhs[few, 0] / np.maximum(m[0, 0][few], 1e-12)
    return LocalFits(C, e1, e2, normals, coef, s)


def project(P: np.ndarray, cell: np.ndarray, fits: LocalFits) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project scan points P (N,3) on the fit of their grid cell (N,) int.

    Returns (smoothed points (N,3), unit normals (N,3), residual along the normal (N,) metres).
    """
    c, e1, e2, n = fits.centre[cell], fits.e1[cell], fits.e2[cell], fits.n[cell]
    k = fits.coef[cell]
    d = P - c
    x = np.einsum("ij,ij->i", d, e1)
    y = np.einsum("ij,ij->i", d, e2)
    h = np.einsum("ij,ij->i", d, n)
    s = fits.scale_m
    xs, ys = x / s, y / s
    z = k[:, 0] + k[:, 1] * xs + k[:, 2] * ys + k[:, 3] * xs * xs + k[:, 4] * xs * ys + k[:, 5] * ys * ys
    zx = (k[:, 1] + 2 * k[:, 3] * xs + k[:, 4] * ys) / s
    zy = (k[:, 2] + k[:, 4] * xs + 2 * k[:, 5] * ys) / s
    out = P + n * (z - h)[:, None]
    nn = n - zx[:, None] * e1 - zy[:, None] * e2
    nn /= np.linalg.norm(nn, axis=1, keepdims=True)
    return out, nn, h - z
