"""One hypothesise-and-verify driver for the robust fits: RANSAC and MSAC over caller-made minimal samples.

Maths
-----
A robust fit draws K minimal samples Sₖ (5 points for a conic, 3 for a circle or for the horizon's
eq. H1), computes the model θₖ exactly through each, and scores it on the residuals rᵢ(θₖ) of the
points (or of a fixed subset of them) with a loss ρ and threshold t:

    Cₖ = Σᵢ ρ(rᵢ(θₖ)),   k* = argminₖ Cₖ  (the first one on ties)                      (R1)

RANSAC (Fischler & Bolles 1981; steps 3–4 of Mortari et al.'s "RANSAC for circle and ellipse":
count the Nₖ points farther than d_min from the curve, keep the smallest Nₖ) is the 0–1 loss

    ρ(r) = 0 if |r| ≤ t, 1 otherwise      (Cₖ = Nₖ, the number of outliers)           (R2)

MSAC (Torr & Zisserman 2000, the M-estimator variant introduced beside MLESAC; used for the limb
ellipse by Christian & Lightsey 2012 and Du et al. 2016 §5.1) truncates the quadratic instead,

    ρ(r) = r² if r² < t², t² otherwise                                                (R3)

so hypotheses with the same inlier count are ranked by how tightly their inliers fit.  The
winner's inliers are |r| ≤ t for RANSAC (Mortari's d_min test) and |r| < t for MSAC (the
quadratic branch of eq. R3).  A residual that is not finite (a hypothesis whose predicted σ is 0,
say) is an outlier under both rules.

Division of labour
------------------
The driver owns only eq. R1–R3 and the bookkeeping.  The caller keeps what makes its algorithm:
the sample generation (the ellipse's seeded random 5-point draws, the circle's non-repeating
Pyramid triads, the horizon's random triads), the vectorised exact model through each sample
with its own test of which samples are usable, and the residual (Sampson distance in px, circle
distance in px, normalised horizon residual yᵢ/σᵢ), so the same samples in the same order give
the same floats as a hand-written loop.

Tuning
------
``threshold`` is in the unit of the residual: a few one-sigmas of the inlier noise (MSAC's t² is
also the cost of an outlier, so a threshold far above the noise lets outliers' near neighbours
in cheaply).  RANSAC's count is blind to how well the inliers fit, so prefer MSAC unless the paper
being reproduced counts (Mortari et al.).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from opnav.failure import Failure, FailureCode

F64 = NDArray[np.float64]

__all__ = ["Consensus", "Scoring", "hypothesise_and_verify"]


class Scoring(StrEnum):
    """Loss ρ of eq. (R1) that ranks the hypotheses."""

    RANSAC = "ransac"
    """0–1 loss, eq. (R2): the number of points with |r| > t (Mortari et al.'s Nₖ)."""
    MSAC = "msac"
    """Truncated quadratic, eq. (R3): Σ min(r², t²) (Torr & Zisserman 2000)."""


@dataclass(frozen=True, slots=True)
class Consensus:
    """The winning hypothesis of :func:`hypothesise_and_verify`.

    Attributes
    ----------
    model : ndarray
        The winner: one row of the models ``fit`` returned, shape as the caller's model (e.g. (3, 3)).
    sample : ndarray (m,), int
        Point indices of its minimal sample (a row of ``samples``).
    inliers : ndarray (N,), bool
        Points within the threshold of the winner (|r| ≤ t for RANSAC, |r| < t for MSAC), over the
        points ``inlier_residuals`` covers (by default the scored points).
    cost : float
        Its cost Cₖ* of eq. (R1): outliers among the scored points (RANSAC) or Σ min(r², t²) (MSAC).
    n_samples : int
        Samples tested, usable or not (K).
    n_usable : int
        Samples that gave a model (J ≤ K).
    """

    model: NDArray
    sample: NDArray[np.intp]
    inliers: NDArray[np.bool_]
    cost: float
    n_samples: int
    n_usable: int


def hypothesise_and_verify(
    samples: ArrayLike,
    fit: Callable[[NDArray[np.intp]], tuple[NDArray, NDArray[np.bool_]]],
    residuals: Callable[[NDArray], F64],
    *,
    threshold: float,
    scoring: Scoring = Scoring.MSAC,
    inlier_residuals: Callable[[NDArray], F64] | None = None,
) -> Consensus | Failure:
    """Score one exact model per minimal sample and keep the best (eq. R1–R3).

    Parameters
    ----------
    samples : array_like (K, m), int
        Point indices of the K minimal samples, in the order they are to be tested (ties go to the
        first); the caller draws them (seeded random draws, non-repeating triads, ...).
    fit : callable
        ``fit(samples) -> (models, usable)``: ``usable`` (K,) bool marks the samples that give a model
        and ``models`` (J, ...) holds those J models, in sample order (vectorised over samples).
    residuals : callable
        ``residuals(models) -> (J, n)``: residuals of the n scoring points for each model, in the unit
        of ``threshold`` (signed or not).
    threshold : float
        t of eq. (R2)/(R3), > 0 (``inf`` makes MSAC a plain least-squares ranking).
    scoring : Scoring
        RANSAC outlier count (eq. R2) or MSAC truncated quadratic (eq. R3).
    inlier_residuals : callable, optional
        ``inlier_residuals(model) -> (N,)``: residuals of every point for the winner, from which the
        inlier mask is formed; default the winner's row of ``residuals`` (the scored points).

    Returns
    -------
    Consensus, or a falsy Failure (``degenerate_points``) when no sample gives a model.

    Raises
    ------
    ValueError
        ``samples`` not a 2-D integer array, ``threshold`` not positive, or ``fit``/``residuals``
        returning the wrong shapes.

    References
    ----------
    Torr & Zisserman 2000 (MSAC); Mortari, de Dilectis & Zanetti, "Position estimation using image
    derivative" (RANSAC steps 1–4, non-repeating triads); Du et al. 2016 §5.1 (MSAC around the
    ellipse fit of eq. 26–32).

    Examples
    --------
    A constant among outliers, one point per sample:

    >>> x = np.array([0.1, -0.1, 0.0, 5.0])
    >>> best = hypothesise_and_verify(np.arange(4)[:, None], lambda s: (x[s[:, 0]], np.ones(len(s), bool)),
    ...                               lambda m: x[None, :] - m[:, None], threshold=0.5)
    >>> float(best.model), best.inliers.tolist()
    (0.0, [True, True, True, False])
    """
    idx = np.asarray(samples)
    if idx.ndim != 2 or idx.dtype.kind not in "iu":
        raise ValueError(f"samples must be a 2-D integer array (K, m), got {idx.dtype} of shape {idx.shape}")
    if not threshold > 0:
        raise ValueError(f"threshold must be positive, got {threshold!r}")
    scoring = Scoring(scoring)
    K = idx.shape[0]
    models, usable = fit(idx)
    usable = np.asarray(usable)
    if usable.shape != (K,) or usable.dtype != np.bool_:
        raise ValueError(f"fit must return a ({K},) bool usable mask, got {usable.dtype} of shape {usable.shape}")
    J = int(np.count_nonzero(usable))
    if len(models) != J:
        raise ValueError(f"fit returned {len(models)} models for {J} usable samples")
    if J == 0:
        return Failure(FailureCode.DEGENERATE_POINTS, f"none of {K} minimal samples gave a model")
    r = np.asarray(residuals(models))
    if r.ndim != 2 or r.shape[0] != J:
        raise ValueError(f"residuals must return ({J}, n) for {J} models, got shape {r.shape}")
    if scoring is Scoring.MSAC:
        sq = r * r
        cost = np.fmin(sq, threshold**2, out=sq).sum(axis=1)  # eq. R3; fmin: a NaN residual costs t²
    else:
        cost = np.count_nonzero(~(np.abs(r) <= threshold), axis=1)  # eq. R2: Nₖ, NaN counts as an outlier
    best = int(np.argmin(cost))  # eq. R1, first on ties
    model = models[best]
    rb = r[best] if inlier_residuals is None else np.asarray(inlier_residuals(model))
    inliers = np.abs(rb) < threshold if scoring is Scoring.MSAC else np.abs(rb) <= threshold
    return Consensus(
        model=model, sample=idx[usable][best], inliers=inliers, cost=float(cost[best]), n_samples=K, n_usable=J
    )
