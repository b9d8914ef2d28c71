"""The renderer keeps the output of the pre-speed-work renderer (``render_reference.py``): signal within
1e-3 DN, image bytes equal, and the same bytes on a second run (determinism)."""

import numpy as np
import pytest
from render_reference import PATH, SCENES, SENSOR, render

TOLERANCE_DN = 1e-3


@pytest.mark.parametrize("name", sorted(SCENES))
def test_render_matches_the_stored_reference(name):
    ref = np.load(PATH)
    out = render(name)
    err_dn = np.abs(out.signal_e - ref[f"{name}_signal_e"]) / SENSOR.gain_e_per_dn
    assert err_dn.max() < TOLERANCE_DN, f"{name}: signal differs by up to {err_dn.max():.2e} DN"
    assert np.count_nonzero(ref[f"{name}_signal_e"]) > 0.1 * out.signal_e.size
    np.testing.assert_array_equal(out.image, ref[f"{name}_image"])
    assert render(name).image.tobytes() == out.image.tobytes()
