"""Reference renders for ``tests/opnav/sim/test_render_reference.py``: small scenes that exercise every
sampling tier (interior, near-limb band, terminator, limb band), the albedo texture, stars, lens
distortion and the sensor model, rendered with a fixed seed.

``data/render_reference.npz`` holds, for each scene, the noise-free signal and the noisy image of the
current renderer and sensor model (numpy 2.4.6), so the test holds later renderers to that output, and
the signal as rendered by commit db97e98 (before the speed work of issue 17), against which issue 17's
deliberate changes are measured (render.py eqs. 4–5).  Rewrite the current arrays, keeping db97e98's::

    python -P tests/render_reference.py

and db97e98's with the renderer of that commit::

    mkdir /tmp/opnav-db97e98 && git archive db97e98 opnav | tar -x -C /tmp/opnav-db97e98
    PYTHONPATH=/tmp/opnav-db97e98 python -P tests/render_reference.py --db97e98
"""

from __future__ import annotations

import os
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from opnav.bodies import get_body
from opnav.camera import Camera
from opnav.sim.render import AU_M, OpticsConfig, SurfaceConfig, render_frame
from opnav.sim.sensor import SensorConfig
from opnav.sim.starfield import random_catalog

PATH = Path(__file__).with_name("data") / "render_reference.npz"
BODY = get_body("moon")
SENSOR = SensorConfig(exposure_s=4e-7, bits=16, hot_pixel_fraction=1e-3, cosmic_rays_per_frame=2.0)
SCENES = {  # name: (width, phase deg, limb radius / width, reflectance, k1, supersample, limb_supersample)
    "full_disk": (96, 20.0, 0.3, "lunar_lambert", 0.0, 2, 8),
    "gibbous_hapke": (96, 70.0, 0.35, "hapke", 0.0, 2, 8),
    "crescent_distorted": (96, 140.0, 0.3, "lommel_seeliger", -0.05, 1, 4),
}


def geometry(name: str):
    """Camera, attitude R_cam_from_body, body centre (camera frame, m) and Sun direction of scene ``name``."""
    width, phase, radius, _, k1, _, _ = SCENES[name]
    cam = Camera.from_fov(np.radians(10.0), width)
    if k1:
        cam = replace(cam, dist=(k1, 0.0, 0.0, 0.0, 0.0))
    rho = BODY.radii_m[0] / np.sin(radius * np.radians(10.0))
    direction = np.array([0.03, -0.02, 1.0])
    r = rho * direction / np.linalg.norm(direction)
    a = np.radians(phase)
    sun = np.cos(a) * (-r / rho) + np.sin(a) * np.array([0.8, 0.6, 0.0])
    sun /= np.linalg.norm(sun)
    R = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    return cam, R, r, sun


def render(name: str, sampling: tuple[int, int] | None = None):
    """``render_frame`` of scene ``name`` (textured Moon, 300-star sky, noise seed 7), at the scene's
    (supersample, limb_supersample) or at ``sampling``."""
    _, _, _, law, _, ss, ls = SCENES[name]
    ss, ls = (ss, ls) if sampling is None else sampling
    cam, R, r, sun = geometry(name)
    dirs, mags = random_catalog(300, seed=3, mag_min=-12.0, mag_max=-8.0)
    form = {"h_function": "1981"} if law == "hapke" else {}  # the H function the stored scene was rendered with
    surface = SurfaceConfig(reflectance=law, albedo=0.12, texture_amplitude=0.2, texture_seed=5, texture_scale=0.08, **form)
    optics = OpticsConfig(psf_sigma_px=0.8, supersample=ss, limb_supersample=ls)
    return render_frame(cam, BODY, R, r, sun, AU_M, surface=surface, optics=optics, sensor=SENSOR,
                        rng=np.random.default_rng(7), stars_dir_cam=dirs, stars_mag=mags)


def main(argv: list[str]) -> int:
    old = argv == ["--db97e98"]
    if argv and not old:
        print("usage: python -P tests/render_reference.py [--db97e98]", file=sys.stderr)
        return 2
    arrays = dict(np.load(PATH)) if PATH.exists() else {}
    for name in SCENES:
        out = render(name)
        if old:
            arrays[f"{name}_signal_e_db97e98"] = out.signal_e
        else:
            arrays[f"{name}_signal_e"] = out.signal_e
            arrays[f"{name}_image"] = out.image
    tmp = PATH.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, PATH)
    print(f"wrote {PATH} ({PATH.stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
