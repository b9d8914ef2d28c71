"""Band of one run's time-averaged NEES when the filter's errors are correlated from step to step.

The bounds χ²_{dN}(p)/N of a mean NEES over N steps (d the dimension) hold for N *independent*
normalised errors — N Monte Carlo runs at one time (Bar-Shalom, Li & Kirubarajan, *Estimation with
Applications to Tracking and Navigation*, §5.4.2, eq. 5.4.2-3).  Along one run the estimation errors
of a Kalman filter are correlated: with the prior error e⁻_k = Φ_k e_{k−1} + w_k and the update
e_k = (I − K_k H_k) e⁻_k + K_k v_k, and (I − K H) = P_k P⁻_k⁻¹ for the optimal gain,

    e_k = A_k e_{k−1} + u_k,   A_k = P_k (P⁻_k)⁻¹ Φ_k,   Cov u_k = P_k − A_k P_{k−1} A_kᵀ      (B1)

(u_k = (I − KH) w_k + K v_k is independent of e_{k−1}; Cov u_k equals (I − KH) Q (I − KH)ᵀ + K R Kᵀ, the
Joseph form's terms without the prior).  A predict-only step has A = Φ, Cov u = Q; an
(re-)initialisation A = 0, Cov u = P.  With bias states that barely change (random constants, long τ)
A stays near I and the run holds only a few independent errors: the χ² band is then far too narrow
for a single run.  :func:`nees_band` draws error trajectories from (B1) — the filter's own model of
its errors — and returns the band of the time-averaged position NEES they give.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from filter.ekf import FilterStep


@dataclass(frozen=True)
class NeesBand:
    """Distribution of one run's mean position NEES under the filter's model (B1).

    ``lower``, ``upper``: the central ``probability`` interval; ``median``; ``n_steps`` averaged;
    ``effective_steps``: the number of independent steps with the same variance of the mean,
    2d / Var(mean NEES) (d = 3)."""

    lower: float
    upper: float
    median: float
    n_steps: int
    effective_steps: float


def _sqrt_psd(C: np.ndarray) -> np.ndarray:
    """L with L Lᵀ = C for a symmetric C, negative eigenvalues (round-off) clipped at zero."""
    lam, V = np.linalg.eigh(0.5 * (C + C.T))
    return V * np.sqrt(np.clip(lam, 0.0, None))


class NeesBandRecorder:
    """:func:`nees_band` one step at a time, for a filter that keeps no step history (``keep_steps=False``): the
    ``draws`` error trajectories of (B1) advance with every step fed to :meth:`add`, so memory stays flat
    (draws × n states) and :meth:`band` gives what :func:`nees_band` gives on the same steps."""

    def __init__(self, *, draws: int = 4000, seed: int = 0) -> None:
        self._rng = np.random.default_rng(seed)
        self._draws = int(draws)
        self._e: np.ndarray | None = None
        self._total = np.zeros(self._draws)
        self._previous: FilterStep | None = None
        self._n = 0

    def add(self, step: FilterStep) -> None:
        """Advance the trajectories by one filter step (steps without a state are skipped)."""
        if not step.has_state:
            return
        P, previous = step.P_post, self._previous
        if self._e is None:
            self._e = np.zeros((self._draws, P.shape[0]))
        if previous is None or step.status == "initialised" or step.index != previous.index + 1:
            A, cov_u = np.zeros_like(P), P
        else:
            A = np.linalg.solve(step.P_prior.T, P.T).T @ step.stm  # eq. (B1): P (P⁻)⁻¹ Φ
            cov_u = P - A @ previous.P_post @ A.T
        self._e = self._e @ A.T + self._rng.standard_normal(self._e.shape) @ _sqrt_psd(cov_u).T
        pos = self._e[:, :3]
        self._total += np.einsum("di,di->d", pos, np.linalg.solve(P[:3, :3], pos.T).T)
        self._previous = step
        self._n += 1

    @property
    def n_steps(self) -> int:
        """Steps with a state added so far."""
        return self._n

    def band(self, probability: float = 0.95) -> NeesBand:
        """The band over the steps added so far.

        Raises
        ------
        ValueError
            If no step carried a state, or ``probability`` is not in (0, 1).
        """
        if not 0.0 < probability < 1.0:
            raise ValueError(f"probability must be in (0, 1), got {probability!r}")
        if not self._n:
            raise ValueError("nees_band: no step carries a state (the filter never initialised)")
        mean = self._total / self._n
        a = 0.5 * (1.0 - probability)
        lo, med, hi = np.quantile(mean, [a, 0.5, 1.0 - a])
        return NeesBand(float(lo), float(hi), float(med), self._n, float(6.0 / np.var(mean)))


def nees_band(steps: Sequence[FilterStep], *, probability: float = 0.95, draws: int = 4000, seed: int = 0) -> NeesBand:
    """Band of the mean position NEES over the steps that carry a state, from ``draws`` error
    trajectories of (B1) (module notes); the NEES of each step uses its posterior position block.
    :class:`NeesBandRecorder` fed the steps in turn; its :meth:`~NeesBandRecorder.band` raises ValueError if no step
    carries a state or ``probability`` is not in (0, 1)."""
    recorder = NeesBandRecorder(draws=draws, seed=seed)
    for step in steps:
        recorder.add(step)
    return recorder.band(probability)
