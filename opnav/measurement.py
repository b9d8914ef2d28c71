"""The measurement record handed from the limb stages to the filter.

Everything is in the camera frame of the frame's *measured* attitude, SI units (m, rad) and
ideal (distortion-free) pixels, (u, v) = (column, row).  A failed measurement is the same type
with ``status != "ok"``, a ``reason`` and NaN-filled numbers; it is falsy, so callers write
``if not meas:``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def _nan(*shape: int) -> F64:
    return np.full(shape, np.nan)


@dataclass(frozen=True)
class Measurement:
    """Line of sight, apparent size, range and horizon position of one body in one frame.

    Attributes
    ----------
    t_ns : int
        Mid-exposure time, ns since the Unix epoch.
    method : str
        Extraction method that produced the limb points (e.g. ``"du"``).
    status, reason : str
        ``"ok"`` and ``""``, or a failure code and a human-readable reason.
    center_px : ndarray (2,), px
        Projection of the estimated body centre, ideal pixels.
    center_cov_px2 : ndarray (2, 2), px²
    los_cam : ndarray (3,)
        Unit vector camera → body centre, camera frame.
    los_cov : ndarray (3, 3)
        Covariance of ``los_cam``; rank 2 (in the plane orthogonal to ``los_cam``).
    apparent_radius_rad, apparent_radius_sigma_rad : float, rad
        Apparent angular radius of the body (geometric mean of the limb cone's principal
        half-angles; asin(R/ρ) for a sphere) and its one-sigma.
    range_m, range_sigma_m : float, m
        Camera-to-centre distance and its one-sigma; NaN if no body shape was given.
    position_cam_m : ndarray (3,), m
        Body centre in the camera frame (horizon solve); NaNs if no body shape was given.
    position_cov_cam_m2 : ndarray (3, 3), m²
    n_points : int
        Limb points given to the solver.
    n_rejected : int
        Limb points rejected by the residual test.
    inliers : ndarray (n_points,) of bool
        Mask of the points kept (empty if not applicable).
    nis : float
        Normalised residual statistic of the kept points, Σ r²/σ² / (n − dof); ≈ 1 when the
        limb-point covariance model is right.  NaN if not computed.
    """

    t_ns: int
    method: str
    status: str
    reason: str
    center_px: F64
    center_cov_px2: F64
    los_cam: F64
    los_cov: F64
    apparent_radius_rad: float
    apparent_radius_sigma_rad: float
    range_m: float
    range_sigma_m: float
    position_cam_m: F64
    position_cov_cam_m2: F64
    n_points: int
    n_rejected: int
    inliers: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))
    nis: float = float("nan")

    def __bool__(self) -> bool:
        return self.status == "ok"

    @classmethod
    def failure(cls, t_ns: int, method: str, status: str, reason: str, *, n_points: int = 0) -> Measurement:
        """A failed measurement: ``status`` is a short code (e.g. ``"too_few_points"``), numbers are NaN."""
        if status == "ok":
            raise ValueError("Measurement.failure: status must be a failure code, not 'ok'")
        return cls(
            t_ns=int(t_ns),
            method=method,
            status=status,
            reason=reason,
            center_px=_nan(2),
            center_cov_px2=_nan(2, 2),
            los_cam=_nan(3),
            los_cov=_nan(3, 3),
            apparent_radius_rad=float("nan"),
            apparent_radius_sigma_rad=float("nan"),
            range_m=float("nan"),
            range_sigma_m=float("nan"),
            position_cam_m=_nan(3),
            position_cov_cam_m2=_nan(3, 3),
            n_points=int(n_points),
            n_rejected=0,
        )

    def to_dict(self) -> dict:
        """Plain-Python (JSON-ready) view; arrays become nested lists, NaN stays NaN."""
        out: dict = {}
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            out[name] = value.tolist() if isinstance(value, np.ndarray) else value
        return out
