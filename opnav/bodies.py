"""Catalogue of target bodies as triaxial ellipsoids.

Radii are body-fixed semi-axes (a ≥ b ≥ c along the body's x, y, z), m; ``gm`` is the
gravitational parameter, m³/s²; ``j2`` the unnormalised second zonal harmonic referred
to ``reference_radius_m``.  ``naif_id`` is the JPL ephemeris target whose position
stands for the body when computing the Sun direction from DE421 (a barycentre where
DE421 carries no segment for the body itself).  ``self_luminous`` marks a body that emits its light (the
Sun): its limb is not a reflectance limb, so no photometric (reflectance) correction applies to it.

Values: IAU WGCCRE 2015 radii; GM and J2 from JPL planetary and satellite constants.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]


MIN_RADIUS_M, MAX_RADIUS_M = 1.0, 1e10
"""Semi-axes a body may have, m (the Sun's is 7e8 m)."""

@dataclass(frozen=True)
class Body:
    """A target body: name, triaxial radii (m), GM (m³/s²), J2 and its reference radius (m), NAIF ID, and
    whether it emits its own light."""

    name: str
    radii_m: tuple[float, float, float]
    gm: float
    j2: float = 0.0
    reference_radius_m: float = 0.0
    naif_id: int = 0
    self_luminous: bool = False

    def __post_init__(self) -> None:
        radii = tuple(float(r) for r in self.radii_m)
        if len(radii) != 3 or not all(np.isfinite(r) and MIN_RADIUS_M <= r <= MAX_RADIUS_M for r in radii):
            raise ValueError(f"body {self.name!r}: radii_m must be three numbers in [{MIN_RADIUS_M:g}, {MAX_RADIUS_M:g}] m, "
                             f"got {self.radii_m!r}")
        if max(radii) > 1e6 * min(radii):
            raise ValueError(f"body {self.name!r}: radii_m {self.radii_m!r} differ by more than 1e6 times (not a body)")
        object.__setattr__(self, "radii_m", radii)
        if not self.reference_radius_m:
            object.__setattr__(self, "reference_radius_m", max(radii))

    @property
    def mean_radius_m(self) -> float:
        return float(np.cbrt(np.prod(self.radii_m)))

    def shape_matrix(self, R_cam_from_body: ArrayLike | None = None) -> F64:
        """Ellipsoid shape matrix A (x - c)ᵀ A (x - c) = 1, rotated into the camera frame.

        ``R_cam_from_body`` is the 3×3 matrix with v_cam = R v_body; identity when omitted.
        """
        A = np.diag(1.0 / np.square(self.radii_m))
        if R_cam_from_body is None:
            return A
        R = np.asarray(R_cam_from_body, dtype=np.float64)
        return R @ A @ R.T


BODIES: dict[str, Body] = {
    b.name.lower(): b
    for b in (
        Body("Sun", (695700e3, 695700e3, 695700e3), 1.32712440041e20, 2.2e-7, 695700e3, 10, True),  # IAU 2015 nominal radius
        Body("Moon", (1738.1e3, 1738.1e3, 1736.0e3), 4.9028000661e12, 2.0330e-4, 1738.0e3, 301),
        Body("Earth", (6378.137e3, 6378.137e3, 6356.752e3), 3.986004418e14, 1.08262668e-3, 6378.137e3, 399),
        Body("Mars", (3396.19e3, 3396.19e3, 3376.20e3), 4.282837e13, 1.96045e-3, 3396.19e3, 4),
        Body("Jupiter", (71492e3, 71492e3, 66854e3), 1.26686534e17, 1.4736e-2, 71492e3, 5),
        Body("Europa", (1560.8e3, 1560.8e3, 1560.8e3), 3.2027e12, 4.355e-4, 1560.8e3, 5),
        Body("Titan", (2575.15e3, 2574.78e3, 2574.47e3), 8.978e12, 3.16e-5, 2575.0e3, 6),
        Body("Enceladus", (256.6e3, 251.4e3, 248.3e3), 7.211e9, 0.0, 252.1e3, 6),
    )
}


def get_body(name: str) -> Body:
    """Look a body up by name (case-insensitive); the error lists the known names."""
    try:
        return BODIES[name.lower()]
    except KeyError:
        raise ValueError(f"unknown body {name!r}; known bodies: {', '.join(b.name for b in BODIES.values())}") from None


def body_from_radii(radii_m: ArrayLike, *, name: str = "custom", gm: float = 0.0) -> Body:
    """A body from explicit radii (m), for bodies not in the catalogue."""
    return Body(name, tuple(np.asarray(radii_m, dtype=float).tolist()), gm)
