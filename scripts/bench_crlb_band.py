"""Where an image's centre information lies: the Cramér–Rao bound of the whole image against the same bound from the
pixels of the limb band alone (the band the limb-profile fit reads, ``opnav.limb.profile_fit``: 2σ + 3 px inside to
3σ + 3 px outside the limb), on the independent renderer's scenes (``scripts/independent_render.py``).

    python scripts/bench_crlb_band.py [--scenes NAME ...] [--cache DIR]

Prints per scene the per-axis centre σ of the bound (range and brightness known / marginal over them, px) for the whole
image and for the band, and the band's share of the whole image's centre information (range and brightness known).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import independent_render as ir

from opnav.geometry import Ellipse
from opnav.limb.profile_fit import signed_distance


def centre_bounds(mask: np.ndarray, J: list[np.ndarray], var: np.ndarray) -> tuple[float, float]:
    """(σ known, σ marginal) px: √(trace/2) of the (u, v) block's inverse and of the inverse's (u, v) block."""
    F = np.array([[float(np.sum((J[i] * J[j] / var)[mask])) for j in range(4)] for i in range(4)])
    return float(np.sqrt(np.trace(np.linalg.inv(F[:2, :2])) / 2)), float(np.sqrt(np.trace(np.linalg.inv(F)[:2, :2]) / 2))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", nargs="*", default=["lambert_full", "lommel_seeliger_gibbous", "lommel_seeliger_crescent",
                                                     "lunar_lambert_gibbous"])
    ap.add_argument("--cache", type=Path, default=Path("/tmp/opnav_independent_cache"))
    args = ap.parse_args(argv)
    ir.set_cache_dir(str(args.cache))
    print("| scene | whole image σ known / marginal px | limb band σ known / marginal px | band's share of the information |")
    print("|---|---|---|---|")
    for name in args.scenes:
        sc = ir.scene(name)
        tr = ir.truth(sc, crlb=False)
        s, d = sc.sensor, ir.radiance_derivatives(sc)
        J = [ir.exposure_scale(sc) / s.gain_e_per_dn * x for x in (d["u"], d["v"], d["logrho"], ir.blurred_radiance(sc))]
        var = ir.pixel_variance_dn2(sc)
        H, W = var.shape
        vv, uu = np.mgrid[0:H, 0:W]
        x0, axes, ang = ir.conic_ellipse(tr.conic)
        dist, _ = signed_distance(Ellipse(np.asarray(x0), np.asarray(axes), float(ang)),
                                  np.column_stack([uu.ravel(), vv.ravel()]).astype(np.float64))
        dist = dist.reshape(H, W)
        band = (dist > -(2.0 * sc.psf_sigma_px + 3.0)) & (dist < 3.0 * sc.psf_sigma_px + 3.0)
        whole, limb = centre_bounds(np.ones_like(band), J, var), centre_bounds(band, J, var)
        print(f"| {name} | {whole[0]:.5f} / {whole[1]:.5f} | {limb[0]:.5f} / {limb[1]:.5f} | {whole[0] ** 2 / limb[0] ** 2:.2f} |",
              flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
