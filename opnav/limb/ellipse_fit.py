"""Ellipse fitting: Fitzgibbon's direct least squares (Du et al. 2016, eq. 26–32) in the numerically
stable Halir–Flusser form, inside MSAC outlier rejection (Christian & Lightsey 2012).

Halir & Flusser (1998) split the design matrix into the quadratic part D₁ = [x², xy, y²] and the
linear part D₂ = [x, y, 1]; with S₁ = D₁ᵀD₁, S₂ = D₁ᵀD₂, S₃ = D₂ᵀD₂ the linear coefficients are
a₂ = T a₁, T = −S₃⁻¹S₂ᵀ, and a₁ is the eigenvector of C₁⁻¹(S₁ + S₂T) with 4a₁₀a₁₂ − a₁₁² > 0
(the constraint of eq. 27/29, C₁ = [[0,0,2],[0,−1,0],[2,0,0]]).  Points are centred and scaled to
unit RMS radius first (the scatter matrix otherwise spans ~10¹⁶ for 1000-px ellipses) and the
conic is mapped back afterwards.

MSAC (Torr & Zisserman 2000; the driver is ``opnav.robust.hypothesise_and_verify``, eq. R1/R3) draws
``iterations`` random 5-point samples (seeded), computes the exact conic through each (null vector of the 5×6
design, by cofactors), scores (a random subset of ≤ 400) points by the truncated squared Sampson distance
min(d², t²), keeps the best, refits Halir–Flusser on its inliers (d < t) twice,
then refines the conic by Levenberg–Marquardt (MINPACK) on the Sampson distances of the inliers (the algebraic fit
is biased on partial arcs such as crescents).  Centre, semi-axes and angle (eq. 33–36) come from
``opnav.geometry.conic_to_ellipse``, the eigen-decomposition form of the same expressions (no
case split on B = 0 or A ≷ C).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import leastsq

from opnav.failure import Failure, FailureCode
from opnav.geometry import Ellipse, conic_to_ellipse, normalize_conic
from opnav.robust import Scoring, hypothesise_and_verify

F64 = NDArray[np.float64]

MIN_FIT_POINTS = 6
"""Fewest limb points any fit accepts: MSAC draws 5-point samples and needs one more point to test them."""


@dataclass(frozen=True)
class LimbFit:
    """Ellipse fitted to the limb points (ideal pixels).

    ``conic``: 3×3, normalised like ``opnav.geometry.normalize_conic`` (interior negative).
    ``ellipse``: centre/axes/angle of that conic (eq. 33–36). ``inliers``: (N,) bool over LimbPoints.
    ``rms_residual_px``: RMS Sampson distance of the inliers, px. ``n_iterations``: MSAC samples drawn.
    """

    conic: F64
    ellipse: Ellipse
    inliers: NDArray[np.bool_]
    rms_residual_px: float
    n_iterations: int


def _normaliser(uv: F64) -> F64:
    """Similarity H with x_n = H x: centre on the mean, unit RMS radius (conditioning, see note)."""
    m = uv.mean(axis=0)
    s = 1.0 / max(float(np.sqrt(np.mean(np.sum((uv - m) ** 2, axis=1)))), 1e-12)
    return np.array([[s, 0.0, -s * m[0]], [0.0, s, -s * m[1]], [0.0, 0.0, 1.0]])


def _coeffs_to_conic(a: F64) -> F64:
    A, B, C, D, E, F = a
    return np.array([[A, B / 2, D / 2], [B / 2, C, E / 2], [D / 2, E / 2, F]])


def _conic_to_coeffs(C: F64) -> F64:
    return np.array([C[0, 0], 2 * C[0, 1], C[1, 1], 2 * C[0, 2], 2 * C[1, 2], C[2, 2]])


def halir_flusser(uv: F64) -> F64 | Failure:
    """Direct least-squares ellipse (eq. 26–32, Halir–Flusser form) through points (N ≥ 5, 2), px.

    Returns the normalised conic (3×3) or a Failure.
    """
    uv = np.asarray(uv, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"halir_flusser: points must be (N, 2), got shape {uv.shape}")
    if uv.shape[0] < 5:
        return Failure(FailureCode.TOO_FEW_POINTS, f"{uv.shape[0]} points, an ellipse needs 5")
    H = _normaliser(uv)
    x = uv[:, 0] * H[0, 0] + H[0, 2]
    y = uv[:, 1] * H[1, 1] + H[1, 2]
    D1 = np.stack([x * x, x * y, y * y], axis=1)
    D2 = np.stack([x, y, np.ones_like(x)], axis=1)
    S1, S2, S3 = D1.T @ D1, D1.T @ D2, D2.T @ D2
    try:
        T = -np.linalg.solve(S3, S2.T)
    except np.linalg.LinAlgError:
        return Failure(FailureCode.DEGENERATE_POINTS, "the points are collinear")
    M = S1 + S2 @ T
    M = np.array([M[2] / 2.0, -M[1], M[0] / 2.0])  # C₁⁻¹ M
    w, v = np.linalg.eig(M)
    v = np.real(v)
    cond = 4.0 * v[0] * v[2] - v[1] ** 2  # eq. 27: 4AC − B² > 0
    ok = np.flatnonzero(cond > 0)
    if ok.size == 0:
        return Failure(FailureCode.NOT_AN_ELLIPSE, "no eigenvector satisfies 4AC − B² > 0")
    a1 = v[:, ok[np.argmin(np.abs(np.real(w[ok])))]]
    a = np.concatenate([a1, T @ a1])
    return normalize_conic(H.T @ _coeffs_to_conic(a) @ H)


def sampson_distance(C: F64, uv: F64) -> F64:
    """First-order geometric distance xᵀCx / |∇(xᵀCx)| of points (N, 2) to a conic C (3, 3), shape (N,), or to
    each conic of a stack C (K, 3, 3), shape (K, N); px.

    Positive outside the conic for conics normalised with a negative interior.  A stack (MSAC scores
    hundreds of conics at once) forms the three linear forms p·C[0], p·C[1], p·C[2] of the homogeneous
    points p = (x, y, 1) as matrix products; its values equal the one-conic values to rounding, not bit
    for bit.
    """
    C = np.asarray(C, dtype=np.float64)
    if C.shape == (3, 3):
        return sampson_distance_xy(C[0, 0], C[0, 1], C[1, 1], C[0, 2], C[1, 2], C[2, 2], uv[:, 0], uv[:, 1])
    if C.ndim == 3 and C.shape[1:] == (3, 3):
        pt = np.vstack([uv.T, np.ones(uv.shape[0])])  # (3, N) homogeneous points
        gx = C[:, 0, :] @ pt  # ½ ∂/∂x of xᵀCx, (K, N)
        gy = C[:, 1, :] @ pt
        r = C[:, 2, :] @ pt
        r += gx * pt[0]
        r += gy * pt[1]
        gx *= gx  # in place from here: the (K, N) temporaries are most of the cost
        gy *= gy
        gx += gy
        np.sqrt(gx, out=gx)
        gx *= 2.0
        np.maximum(gx, 1e-300, out=gx)
        r /= gx
        return r
    raise ValueError(f"sampson_distance: conic must be (3, 3) or (K, 3, 3), got shape {C.shape}")


def sampson_distance_xy(A: float, B: float, Cc: float, D: float, E: float, F: float, x: F64, y: F64) -> F64:
    """:func:`sampson_distance` to the conic with entries C[0, 0] = A, C[0, 1] = B, C[1, 1] = Cc, C[0, 2] = D,
    C[1, 2] = E, C[2, 2] = F at points (x, y) (the Levenberg–Marquardt loops call it without a 3×3 array)."""
    gx = A * x + B * y + D  # ½ ∂/∂x of xᵀCx
    gy = B * x + Cc * y + E
    r = gx * x + gy * y + D * x + E * y + F  # xᵀCx
    gx *= gx  # in place from here: r / max(2 √(gx² + gy²), 1e-300)
    gy *= gy
    gx += gy
    np.sqrt(gx, out=gx)
    gx *= 2.0
    r /= np.maximum(gx, 1e-300, out=gx)
    return r


def sampson_jacobian(C: F64, uv: F64) -> F64:
    """Derivatives (N, 6) of :func:`sampson_distance` with respect to the coefficients (A, B, C, D, E, F)
    of Ax² + Bxy + Cy² + Dx + Ey + F (``C[0, 1] = B/2``, ``C[0, 2] = D/2``, ``C[1, 2] = E/2``).

    With r = φ·a, φ = (x², xy, y², x, y, 1) (the design row of eq. 26) and ∇ = (P_x, P_y) =
    (2Ax + By + D, Bx + 2Cy + E): d = r/|∇| and ∂d/∂a = φ/|∇| − r (P_x ∂P_x/∂a + P_y ∂P_y/∂a)/|∇|³.
    """
    C = np.asarray(C, dtype=np.float64)
    return np.ascontiguousarray(sampson_jacobian_xy(C[0, 0], C[0, 1], C[1, 1], C[0, 2], C[1, 2], C[2, 2], uv[:, 0], uv[:, 1]).T)


def sampson_jacobian_xy(A: float, B: float, Cc: float, D: float, E: float, F: float, x: F64, y: F64) -> F64:
    """:func:`sampson_jacobian` from the conic's entries (as :func:`sampson_distance_xy`), transposed: (6, N),
    one contiguous row per coefficient (what MINPACK takes with ``col_deriv``)."""
    Ax = A * x
    px = 2.0 * (Ax + B * y + D)
    py = 2.0 * (B * x + Cc * y + E)
    r = (Ax + 2.0 * B * y + 2.0 * D) * x + (Cc * y + 2.0 * E) * y + F
    g2 = px * px
    g2 += py * py
    np.maximum(g2, 1e-300, out=g2)
    ig = 1.0 / np.sqrt(g2)
    q = r * ig
    q /= g2
    kx = q * px  # r P_x / |∇|³
    ky = q * py
    J = np.empty((6, x.size))
    np.subtract(x * ig, kx, out=J[3])  # ∂P_x/∂D = 1
    np.subtract(y * ig, ky, out=J[4])  # ∂P_y/∂E = 1
    J[5] = ig
    np.subtract(x * J[3], x * kx, out=J[0])  # φ_A = x², ∂P_x/∂A = 2x
    J[1] = x * y * ig - kx * y - ky * x  # ∂P_x/∂B = y, ∂P_y/∂B = x
    np.subtract(y * J[4], y * ky, out=J[2])  # φ_C = y², ∂P_y/∂C = 2y
    return J


def _laplace_levels(n_cols: int, n_rows: int) -> list[tuple[NDArray[np.intp], NDArray[np.intp], F64]]:
    """Index tables of the Laplace expansion along the last row: for k = 2 … ``n_rows``, every k-subset S of
    the columns (lexicographic, ``itertools.combinations`` order) and position p in S gives the column S[p],
    the index of S ∖ {S[p]} among the (k−1)-subsets and the sign (−1)^(k−1+p)."""
    levels = []
    prev = {c: i for i, c in enumerate(combinations(range(n_cols), 1))}
    for k in range(2, n_rows + 1):
        subsets = list(combinations(range(n_cols), k))
        cols = np.array(subsets, dtype=np.intp)
        rest = np.array([[prev[sub[:p] + sub[p + 1:]] for p in range(k)] for sub in subsets], dtype=np.intp)
        signs = np.array([(-1.0) ** (k - 1 + p) for p in range(k)])
        levels.append((cols, rest, signs))
        prev = {sub: i for i, sub in enumerate(subsets)}
    return levels


_LAPLACE_5X6 = _laplace_levels(6, 5)  # the last level lists the 5-subsets: all columns but 5, 4, …, 0
_COFACTOR_SIGNS = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])


def _five_point_conics(xn: F64) -> F64:
    """Exact conics (K, 3, 3) through 5-point samples (K, 5, 2) (normalised coordinates)."""
    x, y = xn[..., 0], xn[..., 1]
    G = np.stack([x * x, x * y, y * y, x, y, np.ones_like(x)], axis=-1)  # (K, 5, 6), eq. 26 rows
    # null vector of each 5×6 system by cofactors, a_j = (−1)^j det(G without column j): all minors of
    # the first k rows from those of the first k − 1 (Laplace along row k), vectorised over the samples
    minors = G[:, 0, :]
    for k, (cols, rest, signs) in enumerate(_LAPLACE_5X6, start=1):
        minors = np.einsum("kst,t->ks", G[:, k, cols] * minors[:, rest], signs)
    a = minors[:, ::-1] * _COFACTOR_SIGNS  # 5-subset i omits column 5 − i
    A, B, Cc, D, E, F = a.T
    return np.stack(
        [np.stack([A, B / 2, D / 2], -1), np.stack([B / 2, Cc, E / 2], -1), np.stack([D / 2, E / 2, F], -1)], axis=-2
    )


def _refine_sampson(C0: F64, uv: F64, tol: float = 1e-8) -> F64:
    """Levenberg–Marquardt (MINPACK lmder; relative ``ftol`` = ``xtol`` = ``tol``) on the Sampson distances,
    conic in normalised coordinates."""
    H = _normaliser(uv)
    xn = uv * H[0, 0] + H[:2, 2]
    Cn = normalize_conic(np.linalg.inv(H).T @ C0 @ np.linalg.inv(H))
    a0 = _conic_to_coeffs(Cn)
    x, y = np.ascontiguousarray(xn.T)

    def resid(a: F64) -> F64:  # the distances to _coeffs_to_conic(a / |a|), without the 3×3 array
        A, B, Cc, D, E, F = a / np.sqrt(a.dot(a))  # np.linalg.norm's arithmetic
        return sampson_distance_xy(A, B / 2, Cc, D / 2, E / 2, F, x, y)

    def jac(a: F64) -> F64:  # d is invariant to the scale of a, so ∂d/∂a needs no normalisation term
        A, B, Cc, D, E, F = a
        return sampson_jacobian_xy(A, B / 2, Cc, D / 2, E / 2, F, x, y)

    # MINPACK's LM (lmder, automatic scaling) directly: what least_squares(method="lm", x_scale="jac",
    # max_nfev=50) runs, bit for bit, without its per-evaluation wrapper
    a = leastsq(resid, a0, Dfun=jac, full_output=True, col_deriv=True, ftol=tol, xtol=tol, gtol=1e-8, maxfev=50)[0]
    return normalize_conic(H.T @ _coeffs_to_conic(a / np.linalg.norm(a)) @ H)


def msac_ellipse(
    uv: F64,
    *,
    iterations: int = 200,
    threshold_px: float = 0.5,
    seed: int = 0,
    refine: bool = True,
    max_score_points: int = 400,
    refine_tol: float = 1e-8,
) -> LimbFit | Failure:
    """Robust ellipse fit: MSAC around the Halir–Flusser fit (module note).

    Parameters
    ----------
    uv : ndarray (N, 2), px
    iterations : int
        Random 5-point samples.
    threshold_px : float
        Inlier threshold t on the Sampson distance, px.
    seed : int
        Sampler seed.
    refine : bool
        Final Sampson-distance refinement on the inliers.
    max_score_points : int
        Samples are scored on a random subset of this many points (the refits use all of them).
    refine_tol : float
        Relative ``ftol``/``xtol`` of the Levenberg–Marquardt refinement.

    Returns
    -------
    LimbFit (conic, ellipse, inlier mask, RMS residual), or a Failure.
    """
    uv = np.asarray(uv, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"msac_ellipse: points must be (N, 2), got shape {uv.shape}")
    n = uv.shape[0]
    if n < MIN_FIT_POINTS:
        return Failure(FailureCode.TOO_FEW_POINTS, f"{n} limb points, MSAC needs at least {MIN_FIT_POINTS}")
    rng = np.random.default_rng(seed)
    idx = np.argsort(rng.random((iterations, n)), axis=1)[:, :5] if n <= 64 else rng.integers(0, n, size=(iterations, 5))
    score_idx = rng.choice(n, size=min(n, max_score_points), replace=False) if n > max_score_points else slice(None)
    H = _normaliser(uv)
    xn = uv * H[0, 0] + H[:2, 2]
    xs = xn[score_idx]

    def conics(samples: NDArray[np.intp]) -> tuple[F64, NDArray[np.bool_]]:
        """Exact conics through the 5-point samples (normalised coordinates) that are ellipses of 5 distinct points."""
        Cs = _five_point_conics(xn[samples])
        det2 = Cs[:, 0, 0] * Cs[:, 1, 1] - Cs[:, 0, 1] ** 2  # eq. 27: 4AC − B² > 0
        srt = np.sort(samples, axis=1)
        usable = (det2 > 0) & np.all(srt[:, 1:] != srt[:, :-1], axis=1)
        return Cs[usable], usable

    def scored_px(Cs: F64) -> F64:
        """Sampson distances (K, n) of the scoring points, normalised → px (similarity scale), in place."""
        d = sampson_distance(Cs, xs)
        d /= H[0, 0]
        return d

    msac = hypothesise_and_verify(
        idx,
        conics,
        scored_px,
        threshold=threshold_px,
        scoring=Scoring.MSAC,
        inlier_residuals=lambda Cn: sampson_distance(H.T @ Cn @ H, uv),  # back to pixels
    )
    if not msac:
        return Failure(FailureCode.NOT_AN_ELLIPSE, "no 5-point sample gave an ellipse")
    best = H.T @ msac.model @ H  # back to pixels
    inliers = msac.inliers
    C = best
    for _ in range(2):
        if inliers.sum() < MIN_FIT_POINTS:
            return Failure(FailureCode.TOO_FEW_INLIERS, f"{int(inliers.sum())} of {n} points within {threshold_px} px")
        fit = halir_flusser(uv[inliers])
        if not isinstance(fit, np.ndarray):
            return fit
        C = fit
        d = sampson_distance(C, uv)
        inliers = np.abs(d) < threshold_px
    if refine and inliers.sum() >= MIN_FIT_POINTS:
        C = _refine_sampson(C, uv[inliers], refine_tol)
        d = sampson_distance(C, uv)
        inliers = np.abs(d) < threshold_px
    try:
        ell = conic_to_ellipse(C)
    except ValueError as exc:
        return Failure(FailureCode.NOT_AN_ELLIPSE, f"{exc}")
    r = d[inliers]
    return LimbFit(
        conic=normalize_conic(C),
        ellipse=ell,
        inliers=inliers,
        rms_residual_px=float(np.sqrt(np.mean(r * r))) if r.size else float("nan"),
        n_iterations=int(iterations),
    )
