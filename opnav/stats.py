"""χ² consistency bands and gates: the one place the mean-χ² interval is computed.

If n statistics are independent χ²(d) values (NEES of n runs or frames, NIS of n updates), n times
their mean is χ²(d·n), so the two-sided interval holding the mean with probability p is

    [χ²_{d·n}((1 − p)/2) / n,  χ²_{d·n}((1 + p)/2) / n]

(Bar-Shalom, Li & Kirubarajan 2001, §5.4.2).  n = 1 is the band of a single value.  The tail
probabilities are formed in decimal from the shortest repr of p and then rounded once, so p = 0.95
gives exactly the doubles 0.025 and 0.975 (in binary, (1 − 0.95)/2 is 0.025000000000000022).

Base layer: imports only numpy and scipy.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass
from decimal import Decimal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import gammaincinv

__all__ = ["ChiSquareBand", "chi2_gate", "chi2_quantile", "mean_chi2_band"]


@dataclass(frozen=True)
class ChiSquareBand:
    """Two-sided interval [lower, upper] that holds a (mean) χ² statistic with ``probability``."""

    lower: float
    upper: float
    probability: float

    @property
    def bounds(self) -> tuple[float, float]:
        """(lower, upper)."""
        return self.lower, self.upper

    def contains(self, value: float) -> bool:
        """True if lower ≤ value ≤ upper (edges inside; NaN is outside)."""
        return bool(self.lower <= value <= self.upper)

    def inside(self, values: ArrayLike) -> NDArray[np.bool_]:
        """Elementwise :meth:`contains`: lower ≤ values ≤ upper."""
        v = np.asarray(values)
        return (v >= self.lower) & (v <= self.upper)


def _positive_int(name: str, value: int) -> int:
    try:
        k = operator.index(value)
    except TypeError:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}") from None
    if k < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return k


def chi2_quantile(probability: ArrayLike, dof: ArrayLike) -> NDArray[np.float64]:
    """χ²(``dof``) quantile at ``probability`` (broadcast; inf at 1, NaN outside [0, 1]): 2 P⁻¹(dof/2, p), P the
    regularised lower incomplete gamma function — ``scipy.stats.chi2.ppf``'s own formula and the same doubles, without
    importing ``scipy.stats`` (≈ 0.3 s of every command's start-up)."""
    return 2.0 * gammaincinv(np.asarray(dof, dtype=np.float64) / 2.0, probability)


def _tails(probability: float) -> tuple[float, float]:
    """(1 − p)/2 and (1 + p)/2, computed in decimal from repr(p) and rounded once to a double."""
    p = Decimal(repr(float(probability)))
    return float((1 - p) / 2), float((1 + p) / 2)


def mean_chi2_band(dof: int, n: int, probability: float = 0.95) -> ChiSquareBand:
    """Band of the mean of ``n`` independent χ²(``dof``) values: χ²_{dof·n}((1 ∓ p)/2) / n.

    ``n = 1`` is the band of one χ²(dof) value.  Raises ValueError for dof < 1, n < 1 (or not
    integers) and probability outside (0, 1).
    """
    dof = _positive_int("dof", dof)
    n = _positive_int("n", n)
    if not 0.0 < probability < 1.0:
        raise ValueError(f"probability must be in (0, 1), got {probability!r}")
    lo, hi = chi2_quantile(_tails(probability), dof * n) / n
    return ChiSquareBand(float(lo), float(hi), float(probability))


def chi2_gate(dof: int, probability: float) -> float:
    """χ²(``dof``) quantile at ``probability``: the statistic above which a value is rejected
    (inf for probability ≥ 1, i.e. no gate).  Raises ValueError for dof < 1 or probability ≤ 0."""
    dof = _positive_int("dof", dof)
    if not probability > 0.0:
        raise ValueError(f"probability must be > 0, got {probability!r}")
    return float("inf") if probability >= 1.0 else float(chi2_quantile(probability, dof))
