"""The floor calibration's reference frames (``opnav.sim.limb_scenarios.reference_signal``, issue 12): the same
scene rendered unblurred on a finer grid, blurred there and binned, against this project's renderer."""

from __future__ import annotations

import numpy as np

from opnav.sim.limb_scenarios import LimbScenario, build, reference_signal
from opnav.sim.render import OpticsConfig, SurfaceConfig


def test_the_reference_frame_holds_the_renderers_flux_and_limb_and_converges_with_the_grid():
    """A 40 px Minnaert disk at PSF 0.7 px: the reference keeps the renderer's total flux to 5e-4 (1.2e-4 at 16×), differs from it by
    at most 1 % of the peak (the limb pixels, where the renderer samples a pixel 8 × 8), is zero far from the body, and
    the 8× grid's frame lies nearer the 16× one than the 4× one does."""
    sc = build(LimbScenario("reference", size=160, radius_px=40.0, center_px=(80.3, 79.6), phase_deg=30.0, sun_azimuth_deg=20.0,
                            surface=SurfaceConfig(reflectance="minnaert"), optics=OpticsConfig(psf_sigma_px=0.7)))
    refs = {f: reference_signal(sc, f) for f in (4, 8, 16)}
    peak = sc.signal_e.max()
    for f, ref in refs.items():
        assert ref.shape == sc.signal_e.shape
        assert abs(ref.sum() / sc.signal_e.sum() - 1.0) < 5e-4, f
        assert np.max(np.abs(ref - sc.signal_e)) < 0.01 * peak, f
        assert np.all(ref[:, :10] == 0.0) and np.all(ref[:10, :] == 0.0), f
    assert np.max(np.abs(refs[8] - refs[16])) < 0.7 * np.max(np.abs(refs[4] - refs[16]))
