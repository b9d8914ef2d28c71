"""Albedo patterns at the limb, held out: the limb offsets a texture leaves on the corrected limb against the σ the
measurement states for them, on the independent renderer (``scripts/independent_render.py``, never used to
calibrate), many texture seeds per configuration.

    python scripts/bench_albedo_offsets.py [--seeds 8]     # ≈ 2 min

For each configuration (law, texture contrast and lattice cells, apparent radius) and texture seed (random phase
10–70° and Sun position angle): the product path's corrected limb (``photometric_extract``, law given, default
settings), its arc-mean and first-harmonic offsets b₀, b₁, b₂ from the exact limb conic, and the σ₀, σ₁ the
measurement states for them (``Measurement.offset_sigma_px`` of ``measure_image``: model floor, law and PSF terms,
the persistent pattern's share, eq. H6, and the albedo-contrast floor, eq. C2 of
``opnav.measure.pipeline.albedo_offset_sigma``).  z = b/σ; an honest
σ gives an RMS z of 1.  The albedo contrast c and the pattern's relative correlation length ℓ (eq. C3,
``opnav.measure.pipeline.albedo_length``) measured on the lit disk are printed beside it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import independent_render as ir

from opnav.bodies import body_from_radii
from opnav.limb import ExtractionConfig
from opnav.limb.ellipse_fit import sampson_distance
from opnav.measure.pipeline import Photometry, albedo_length, measure_image
from opnav.photometry import ReflectanceLaw

CONFIGS = (  # law, contrast, lattice cells (feature ≈ 2.1/cells radii), radius px
    ("lunar_lambert", 0.2, 42, 30.0),
    ("lunar_lambert", 0.2, 42, 100.0),
    ("lunar_lambert", 0.2, 42, 200.0),
    ("lommel_seeliger", 0.15, 96, 100.0),
    ("lunar_lambert", 0.2, 20, 100.0),
    ("lunar_lambert", 0.2, 96, 200.0),
    ("lommel_seeliger", 0.15, 14, 200.0),
)


def offsets(sc, seed: int) -> tuple[float, float, float, float, float, float, float]:
    """(b₀, b₁, b₂, c, σ₀, σ₁, ℓ) of one noisy frame of ``sc``."""
    img = ir.noisy_image(sc, seed)
    truth = ir.truth(sc, crlb=False)
    fm = measure_image(0, img, sc.camera(), ExtractionConfig(), body=body_from_radii(sc.radii_m), R_cam_from_body=sc.R,
                       sun_dir_cam=sc.sun, photometry=Photometry(law=ReflectanceLaw(sc.law, **sc.law_params)))
    e, sigma = fm.extraction, fm.measurement.offset_sigma_px
    inl = e.fit.inliers
    d = sampson_distance(truth.conic, e.limb_points.uv_ideal_px[inl])
    n = e.limb_points.normal[inl]
    b, *_ = np.linalg.lstsq(np.column_stack([np.ones(len(n)), n[:, 0], n[:, 1]]), d, rcond=None)
    prof = e.limb_offsets
    length = albedo_length(prof.albedo_correlation_px, float(np.sqrt(np.prod(e.fit.ellipse.semi_axes_px))))
    return float(b[0]), float(b[1]), float(b[2]), prof.albedo_contrast, float(sigma[0]), float(sigma[1]), length


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--cache", type=Path, default=Path("/tmp/opnav_albedo_cache"), help="cache of the noise-free renders")
    a = ap.parse_args(argv)
    ir.set_cache_dir(a.cache)
    print("| law | contrast | cells | radius px | c measured | ℓ measured | RMS b₀ px | RMS b₁,₂ px | stated σ₀ / σ₁ px | z₀ RMS | z₁ RMS |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for law, amp, cells, radius in CONFIGS:
        params = {"lunar_lambert_L": None} if law == "lunar_lambert" else {}
        rows = []
        for seed in range(a.seeds):
            rng = np.random.default_rng(seed + 100)
            sc = ir.make_scene(f"albedo_{law}_{cells}_{radius:g}_{seed}", law=law, law_params=params, radius_px=radius,
                               centre_px=(530.3, 497.8), phase_deg=float(rng.uniform(10, 70)), sun_pa_deg=float(rng.uniform(0, 360)),
                               texture=ir.Texture(amp, cells, 1.0, seed + 100))
            rows.append(offsets(sc, seed))
        r = np.array(rows)
        z0 = r[:, 0] / r[:, 4]
        z1 = np.r_[r[:, 1], r[:, 2]] / np.r_[r[:, 5], r[:, 5]]
        print(f"| {law} | {amp:g} | {cells} | {radius:g} | {r[:, 3].mean():.3f} | {np.median(r[:, 6]):.2f} | {np.sqrt(np.mean(r[:, 0] ** 2)):.3f} | "
              f"{np.sqrt(np.mean(r[:, 1] ** 2 + r[:, 2] ** 2) / 2):.3f} | {np.sqrt(np.mean(r[:, 4] ** 2)):.3f} / "
              f"{np.sqrt(np.mean(r[:, 5] ** 2)):.3f} | {np.sqrt(np.mean(z0 ** 2)):.2f} | {np.sqrt(np.mean(z1 ** 2)):.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
