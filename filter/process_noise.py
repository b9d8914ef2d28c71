"""Process noise by state-noise compensation (SNC).

Unmodelled accelerations are white noise w(t) of power spectral density q (m²/s³, per axis,
isotropic) entering the velocity: ẋ = f(x) + B w, B = [0; I].  Over a step Δt the discrete
process noise is Q = ∫₀^Δt Φ(Δt, τ) B q Bᵀ Φᵀ(Δt, τ) dτ; with Φ taken as the free-particle
transition [[I, τ I], [0, I]] (the gravity gradient changes Q by O(G Δt²) relative) it is

    Q = q [[Δt³/3 I, Δt²/2 I], [Δt²/2 I, Δt I]]          (Tapley, Schutz & Born, *Statistical Orbit
                                                          Determination*, eq. 4.9.50; Bar-Shalom et
                                                          al., *Estimation with Applications…*, eq. 6.2.3-8)

Tuning: q is the variance growth rate of the velocity, σ_v² ≈ q Δt.  Solar-pressure and
attitude-thruster residuals of a small spacecraft are ~10⁻⁹–10⁻⁸ m/s², i.e. q ≈ 10⁻¹⁴ m²/s³ over
hour-long steps; raise q to make the filter trust measurements more after manoeuvres.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def snc_process_noise(dt_s: float, accel_psd_m2_s3: float) -> F64:
    """Discrete SNC process noise Q (6, 6) over ``dt_s`` seconds (either sign) for PSD ``accel_psd_m2_s3``.

    Raises
    ------
    ValueError
        If the PSD is negative or either argument is not finite.
    """
    if not (np.isfinite(accel_psd_m2_s3) and accel_psd_m2_s3 >= 0):
        raise ValueError(f"snc_process_noise: accel_psd_m2_s3 must be finite and ≥ 0, got {accel_psd_m2_s3!r}")
    if not np.isfinite(dt_s):
        raise ValueError(f"snc_process_noise: dt_s must be finite, got {dt_s!r}")
    dt = abs(float(dt_s))  # a backward step adds the same uncertainty as a forward one
    q = float(accel_psd_m2_s3)
    I3 = np.eye(3)
    return q * np.block([[dt**3 / 3.0 * I3, dt**2 / 2.0 * I3], [dt**2 / 2.0 * I3, dt * I3]])
