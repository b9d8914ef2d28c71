"""The renderer keeps the output of the pre-speed-work renderer (``render_reference.py``, db97e98): the
signal within 1e-3 DN wherever the sampling is unchanged (every pixel not fully covered: the limb band
and outside, stars), within 1e-3 of the peak in the interior, whose rule issue 17 changed (render.py
eq. 5, measured 6.9e-4 here, where the texture's lattice cells are ~1 px wide), the image bytes equal to
the stored ones, and the same bytes on a second run (determinism)."""

import numpy as np
import pytest
from render_reference import BODY, PATH, SCENES, SENSOR, geometry, render

from opnav.sim.render import render_coverage

TOLERANCE_DN = 1e-3
INTERIOR_TOLERANCE = 1e-3  # of the peak signal


@pytest.mark.parametrize("name", sorted(SCENES))
def test_render_matches_the_stored_reference(name):
    ref = np.load(PATH)
    out = render(name)
    old = ref[f"{name}_signal_e"]
    err_dn = np.abs(out.signal_e - old) / SENSOR.gain_e_per_dn
    cam, R, r, _ = geometry(name)
    unchanged = render_coverage(cam, BODY, R, r) < 1
    assert np.count_nonzero(unchanged & (old > 0.01 * old.max())) > 100  # the lit limb band is in it
    assert err_dn[unchanged].max() < TOLERANCE_DN, f"{name}: signal differs by up to {err_dn.max():.2e} DN"
    assert np.abs(out.signal_e - old).max() < INTERIOR_TOLERANCE * old.max()
    assert np.count_nonzero(old) > 0.1 * out.signal_e.size
    np.testing.assert_array_equal(out.image, ref[f"{name}_image"])
    assert render(name).image.tobytes() == out.image.tobytes()
