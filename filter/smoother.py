"""Rauch–Tung–Striebel fixed-interval smoothing over the filter's step records (post-flight studies).

For consecutive steps k, k+1 with posterior (x_k|k, P_k|k) and the next step's prior
(x_{k+1|k}, P_{k+1|k}) and transition Φ_{k+1} (all stored in :class:`filter.ekf.FilterStep`):

    C_k   = P_k|k Φ_{k+1}ᵀ P_{k+1|k}⁻¹
    x_k|N = x_k|k + C_k (x_{k+1|N} − x_{k+1|k})
    P_k|N = P_k|k + C_k (P_{k+1|N} − P_{k+1|k}) C_kᵀ

(Rauch, Tung & Striebel 1965; Särkkä, *Bayesian Filtering and Smoothing*, eqs. 8.2–8.3, in its
extended form where x_{k+1|k} is the non-linear prediction).  Using the stored nonlinear priors
rather than Φ x is why this is our own loop and not filterpy's linear ``rts_smoother``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from filter.ekf import FilterStep

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class SmoothedTrack:
    """Smoothed states ``x`` (N, 6) and covariances ``P`` (N, 6, 6) at ``t_ns`` (N,), for the filter
    steps ``index`` (N,) that carry a state."""

    index: NDArray[np.int64]
    t_ns: NDArray[np.int64]
    x: F64
    P: F64


def rts_smooth(steps: Sequence[FilterStep]) -> SmoothedTrack:
    """Smooth the steps of one filter run (in order).

    Raises
    ------
    ValueError
        If no step carries a state, or the steps are not one run's records in order.

    Notes
    -----
    Smoothing does not cross a (re-)initialisation or a gap without a state: each such segment is
    smoothed on its own.
    """
    live = [s for s in steps if s.has_state]
    if not live:
        raise ValueError("rts_smooth: no step carries a state (the filter never initialised)")
    idx = np.array([s.index for s in live])
    if np.any(np.diff(idx) <= 0):
        raise ValueError("rts_smooth: steps must be one run's records in order")
    n = len(live)
    xs = np.array([s.x_post for s in live])
    Ps = np.array([s.P_post for s in live])
    for k in range(n - 2, -1, -1):
        nxt = live[k + 1]
        if nxt.status == "initialised" or nxt.index != live[k].index + 1:
            continue  # a (re-)initialisation starts a new segment: its last state keeps the filtered value
        # C = P Φᵀ P⁻⁻¹ via a solve with the symmetric predicted covariance
        C = np.linalg.solve(nxt.P_prior, nxt.stm @ live[k].P_post).T
        xs[k] = live[k].x_post + C @ (xs[k + 1] - nxt.x_prior)
        P = live[k].P_post + C @ (Ps[k + 1] - nxt.P_prior) @ C.T
        Ps[k] = 0.5 * (P + P.T)
    return SmoothedTrack(idx, np.array([s.t_ns for s in live], dtype=np.int64), xs, Ps)
