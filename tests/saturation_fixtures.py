"""Small saturated renders with analytic truth (``opnav.sim.limb_scenarios``), for the saturation tests.

Sensor as ``scripts/bench_saturation.py``: gain 8 e⁻/DN, full well 30,000 e⁻ — saturation at
30,000 / 8 + 100 = 3,850 DN, below the 12-bit clip, so the read noise scatters the clipped pixels."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from opnav.sim import limb_scenarios as ls
from opnav.sim.render import OpticsConfig, SurfaceConfig
from opnav.sim.sensor import apply_sensor

FULL_WELL_E = 30000.0
GAIN = 8.0
LEVEL_DN = FULL_WELL_E / GAIN + 100.0
PSF_PX = 0.8


def saturated_scene(phase_deg: float, over: float, *, size: int = 128, radius_px: float = 30.0, bits: int = 12,
                    gain: float = GAIN) -> ls.Scene:
    """A lunar-Lambert body whose brightest pixel collects ``over`` × the full well."""
    c = (size - 1) / 2.0
    s = ls.LimbScenario("saturation", size=size, focal_px=50.0 * size, radius_px=radius_px, center_px=(c + 0.3, c + 1.6),
                        phase_deg=phase_deg, sun_azimuth_deg=200.0, surface=SurfaceConfig(reflectance="lunar_lambert"),
                        optics=OpticsConfig(psf_sigma_px=PSF_PX), peak_e=over * FULL_WELL_E)
    sc = ls.build(s)
    return replace(sc, sensor=replace(sc.sensor, gain_e_per_dn=gain, full_well_e=FULL_WELL_E, bits=bits))


def image(sc: ls.Scene, seed: int = 0) -> np.ndarray:
    return apply_sensor(sc.signal_e, sc.sensor, np.random.default_rng(seed))
