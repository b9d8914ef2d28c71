"""The renderer keeps its stored output (``render_reference.py``): the signal within 1e-3 DN, the image
bytes equal, the same bytes on a second run (determinism); and it stays within 1e-3 of the peak of
the pre-speed-work renderer (db97e98) everywhere, the bound of issue 17's deliberate changes —
the interior rule (render.py eq. 5; measured 6.9e-4 here, where the texture's lattice cells are
~1 px wide) and the exact cut-cell shading depth (eq. 4; 4e-5) — while the limb coverage, which
the sub-pixel truth rests on, is untouched (``test_render.py``)."""

import numpy as np
import pytest
from render_reference import PATH, SCENES, SENSOR, render

TOLERANCE_DN = 1e-3
DB97E98_TOLERANCE = 1e-3  # of the peak signal


@pytest.mark.parametrize("name", sorted(SCENES))
def test_render_matches_the_stored_reference(name):
    ref = np.load(PATH)
    out = render(name)
    err_dn = np.abs(out.signal_e - ref[f"{name}_signal_e"]) / SENSOR.gain_e_per_dn
    assert err_dn.max() < TOLERANCE_DN, f"{name}: signal differs by up to {err_dn.max():.2e} DN"
    old = ref[f"{name}_signal_e_db97e98"]
    assert np.count_nonzero(old) > 0.1 * out.signal_e.size
    assert np.abs(out.signal_e - old).max() < DB97E98_TOLERANCE * old.max()
    np.testing.assert_array_equal(out.image, ref[f"{name}_image"])
    assert render(name).image.tobytes() == out.image.tobytes()
