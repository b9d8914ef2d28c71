"""The renderer keeps its stored output (``render_reference.py``): the signal within 1e-3 DN, the image
bytes equal, the same bytes on a second run (determinism).  Against the pre-speed-work renderer
(db97e98) it differs by up to 1.1e-3 of the peak, from issue 17's deliberate changes — the interior
and near-limb rule (render.py eq. 5) and the exact cut-cell shading depth (eq. 4) — so the test also
holds it at least as close as db97e98 was to a finely sampled render (supersample 8,
limb_supersample 32); the limb coverage, which the sub-pixel truth rests on, is
untouched (``test_render.py``)."""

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
    np.testing.assert_array_equal(out.image, ref[f"{name}_image"])
    assert render(name).image.tobytes() == out.image.tobytes()


@pytest.mark.parametrize("name", sorted(SCENES))
def test_render_is_no_farther_from_a_fine_render_than_db97e98(name):
    """Mean and 99th-percentile pixel errors no larger than db97e98's (measured 0.6–0.9× of them); the
    largest, at the same terminator–limb cusp pixel in both (render.py's known worst case, untouched
    here), within 0.5 % of db97e98's (measured: 0.56×, 1.0001×, 1.0012×)."""
    old = np.load(PATH)[f"{name}_signal_e_db97e98"]
    fine = render(name, sampling=(8, 32)).signal_e
    new_err, old_err = np.abs(render(name).signal_e - fine), np.abs(old - fine)
    assert np.count_nonzero(old) > 0.1 * old.size
    assert new_err.mean() <= old_err.mean(), f"{name}: mean {new_err.mean():.3g} e- vs {old_err.mean():.3g}"
    assert np.percentile(new_err, 99) <= np.percentile(old_err, 99)
    assert new_err.max() <= 1.005 * old_err.max(), f"{name}: {new_err.max():.3g} e- vs db97e98's {old_err.max():.3g}"
