"""The PSF step of this project's renderer (``opnav.sim.render``) against a brute-force reference and against the
independent renderer (``scripts/independent_render.py``), at limb points of every orientation.

    python scripts/bench_render_psf.py [--scene lommel_seeliger_full] [--angles 0 15 ... 180] [--fine 128]

``render_signal`` integrates each pixel (sub-cells at the limb) and then blurs the pixel grid with a sampled
Gaussian (``cv2.GaussianBlur``).  That is exact for shading that is smooth across pixels, not at the limb's step:
the pixel values keep only the area the limb covers, not where in the pixel it lies.  The reference here is a
third computation: rays cast on a ``--fine``² grid per pixel (ray–ellipsoid, the scene's law), averaged into
cells of 1/8 px, blurred at that resolution and binned into pixels — exact to ≈ 1/(2·fine) of the step in
coverage and ≈ 1e-3 in the blur.  Printed per limb orientation (the outward normal's angle from +u): the largest
and RMS pixel difference from the reference, in units of the image's peak, over the 9×9 pixels around the limb
point that are neither dark nor flat, for the independent renderer, this renderer, and this renderer without a
PSF (against the unblurred reference); then the ``du`` limb points on both renderers' images: their mean offset
from the exact limb and its first and fourth harmonics.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter

sys.path.insert(0, str(Path(__file__).resolve().parent))
import independent_render as ir

from opnav.bodies import body_from_radii
from opnav.limb import ExtractionConfig, extract
from opnav.limb.ellipse_fit import sampson_distance
from opnav.sim.render import AU_M, OpticsConfig, SurfaceConfig, render_signal

PATCH_PX = 9
"""Side of the compared pixel patch around each limb point."""
MARGIN_PX = 5
"""Pixels traced beyond the patch on every side, for the blur."""
CELL_PER_PX = 8
"""Cells per pixel side at which the reference is blurred."""


def brute_patch(sc, i0: int, j0: int, fine: int, blur: bool) -> np.ndarray:
    """Reference radiance factor of pixels [j0, j0 + PATCH_PX) × [i0, i0 + PATCH_PX) (rows × cols)."""
    span = PATCH_PX + 2 * MARGIN_PX
    g = (np.arange(span * fine) + 0.5) / fine - 0.5 - MARGIN_PX
    U, V = np.meshgrid(i0 + g, j0 + g)
    d = np.stack([(U - sc.cx) / sc.fx, (V - sc.cy) / sc.fy, np.ones_like(U)], axis=-1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    R, r = np.asarray(sc.R), np.asarray(sc.r)
    A = np.diag(1.0 / np.asarray(sc.radii_m) ** 2)
    db, rb = d @ R, R.T @ r  # body frame: x = Rᵀ(t d − r)
    a = np.einsum("...i,ij,...j->...", db, A, db)
    b = -2.0 * (db @ (A @ rb))
    disc = b * b - 4.0 * a * (rb @ A @ rb - 1.0)
    t = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * a)
    normal = ((t[..., None] * db - rb) @ A) @ R.T
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    sun = np.asarray(sc.sun) / np.linalg.norm(sc.sun)
    mu0, mu = normal @ sun, -(normal * d).sum(axis=-1)
    lit = (disc > 0) & (mu0 > 0) & (mu > 0)
    alpha = np.arccos(np.clip(-(d @ sun), -1.0, 1.0))
    f = np.where(lit, ir.reflectance(sc.law, np.where(lit, mu0, 1.0), np.where(lit, mu, 1.0), alpha, **sc.law_params), 0.0)
    k = fine // CELL_PER_PX
    n = span * CELL_PER_PX
    cells = f.reshape(n, k, n, k).mean(axis=(1, 3))
    if blur:
        cells = gaussian_filter(cells, sc.psf_sigma_px * CELL_PER_PX, mode="constant", truncate=5.0)
    px = cells.reshape(span, CELL_PER_PX, span, CELL_PER_PX).mean(axis=(1, 3))
    return px[MARGIN_PX:-MARGIN_PX, MARGIN_PX:-MARGIN_PX]


def patch_errors(img: np.ndarray, ref: np.ndarray, i0: int, j0: int, peak: float) -> tuple[float, float]:
    """(max, RMS) of |img − ref| / peak over the patch's pixels between 2 % and 98 % of the reference's peak
    (each image scaled to the reference on its pixels above half the patch's peak)."""
    patch = img[j0:j0 + PATCH_PX, i0:i0 + PATCH_PX]
    bright = ref > 0.5 * ref.max()
    scale = np.median(ref[bright] / patch[bright])
    e = np.abs(patch * scale - ref)[(ref > 0.02 * ref.max()) & (ref < 0.98 * ref.max())] / peak
    return float(e.max()), float(np.sqrt(np.mean(e * e)))


def limb_harmonics(img: np.ndarray, sc, conic: np.ndarray) -> tuple[float, float, float]:
    """``du``'s raw limb points: mean offset from the exact limb (px, + outward), |first| and |fourth harmonic|."""
    res = extract(img, sc.camera(), ExtractionConfig(), sun_dir_cam=sc.sun, body=body_from_radii(sc.radii_m),
                  R_cam_from_body=sc.R)
    p = res.limb_points
    d = sampson_distance(conic, p.uv_ideal_px)  # + outward (the conic is negative inside)
    phi = np.arctan2(p.normal[:, 1], p.normal[:, 0])
    modes = np.column_stack([np.ones_like(phi), np.cos(phi), np.sin(phi), np.cos(4 * phi), np.sin(4 * phi)])
    c, *_ = np.linalg.lstsq(modes, d, rcond=None)
    return float(c[0]), float(np.hypot(c[1], c[2])), float(np.hypot(c[3], c[4]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="lommel_seeliger_full")
    ap.add_argument("--angles", type=float, nargs="*", default=list(range(0, 181, 15)),
                    help="outward limb normal angles from +u, deg")
    ap.add_argument("--fine", type=int, default=128, help="reference rays per pixel side (a multiple of 8)")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/opnav_independent_cache"))
    args = ap.parse_args(argv)
    if args.fine % CELL_PER_PX:
        ap.error(f"--fine must be a multiple of {CELL_PER_PX}, got {args.fine}")
    ir.set_cache_dir(args.cache)
    sc = ir.scene(args.scene)
    cam, body = sc.camera(), body_from_radii(sc.radii_m)
    conic = ir.limb_conic(sc)
    centre, axes, _ = ir.conic_ellipse(conic)
    indep = ir.blurred_radiance(sc)
    ours = {}
    for psf in (sc.psf_sigma_px, 0.0):
        ours[psf], _ = render_signal(cam, body, np.asarray(sc.R), np.asarray(sc.r), np.asarray(sc.sun), AU_M,
                                     surface=SurfaceConfig(reflectance=sc.law, **{k: v for k, v in sc.law_params.items()
                                                                                   if k in SurfaceConfig.__dataclass_fields__}),
                                     optics=OpticsConfig(psf_sigma_px=psf), exposure_s=1.0)
    print(f"scene {args.scene} ({sc.law}, PSF σ {sc.psf_sigma_px} px, limb radius {np.sqrt(np.prod(axes)):.1f} px), "
          f"reference {args.fine}² rays per pixel\n")
    print("| normal angle deg | independent: max / RMS | opnav.sim.render: max / RMS | opnav.sim.render, no PSF: max / RMS |")
    print("|---|---|---|---|")
    rows = []
    for angle in args.angles:
        n = np.array([np.cos(np.radians(angle)), np.sin(np.radians(angle))])
        p = np.asarray(centre) + np.sqrt(np.prod(axes)) * n
        i0, j0 = round(p[0]) - PATCH_PX // 2, round(p[1]) - PATCH_PX // 2
        ref, ref0 = brute_patch(sc, i0, j0, args.fine, True), brute_patch(sc, i0, j0, args.fine, False)
        e = (patch_errors(indep, ref, i0, j0, ref.max()), patch_errors(ours[sc.psf_sigma_px], ref, i0, j0, ref.max()),
             patch_errors(ours[0.0], ref0, i0, j0, ref0.max()))
        rows.append(e)
        print(f"| {angle:.0f} | " + " | ".join(f"{a:.4f} / {b:.4f}" for a, b in e) + " |", flush=True)
    med = np.median(np.array(rows), axis=0)
    print("| median | " + " | ".join(f"{a:.4f} / {b:.4f}" for a, b in med) + " |")
    print("\n| image | du mean offset px | first harmonic px | fourth harmonic px |")
    print("|---|---|---|---|")
    for name, img in (("independent", indep), ("opnav.sim.render", ours[sc.psf_sigma_px])):
        scaled = 100.0 + 3000.0 * img / img.max()
        print(f"| {name} | " + " | ".join(f"{x:+.4f}" for x in limb_harmonics(scaled, sc, conic)) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
