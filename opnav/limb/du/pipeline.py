"""Du et al. 2016's limb extraction (methods ``du``, ``du-poly``, ``du-gauss``).

Du, Wang, Chen, Fang & Su, *A High-accuracy Extraction Algorithm of Planet Centroid Image in
Deep-space Autonomous Optical Navigation*, Journal of Navigation 69 (2016), DOI 10.1017/S0373463315000788:

    segmentation (§3, eq. 4; ``opnav.limb.segmentation``)  →  Prewitt + NMS (eq. 5–9; ``opnav.image.gradient``)
    →  Sun-side pseudo-edge removal (eq. 10–11; ``opnav.limb.pseudo_edge``)
    →  sub-pixel relocation: ``du`` — Zernike moments (eq. 12–25; ``opnav.limb.du.zernike``) with an
       edge-width correction, then a per-point least-squares fit of a pixel-integrated blurred step
       (``opnav.limb.edge_profile``; ``ExtractionConfig.profile_refine``); ``du-poly`` / ``du-gauss`` —
       Du's comparison methods (§6; ``opnav.limb.du.subpixel_baselines``)
    →  the shared fit (Halir–Flusser + MSAC, eq. 26–36, and the body-constrained refit; ``opnav.limb.fit``).
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import NDArray

from opnav.bodies import Body
from opnav.camera import Camera
from opnav.failure import Failure, FailureCode
from opnav.image.gradient import edge_candidates, prewitt
from opnav.image.patches import gather_patches
from opnav.limb.du.subpixel_baselines import gaussian_subpixel, polynomial_subpixel
from opnav.limb.du.zernike import estimate_blur_px, step_model, zernike_subpixel
from opnav.limb.edge_profile import refine_edges
from opnav.limb.ellipse_fit import MIN_FIT_POINTS
from opnav.limb.fit import fit_limb
from opnav.limb.points import limb_points, outward_normals
from opnav.limb.pseudo_edge import hull_band, remove_pseudo_edges
from opnav.limb.result import ExtractionResult
from opnav.limb.segmentation import segment
from opnav.limb.types import ExpectedBody, ExtractionConfig

F64 = NDArray[np.float64]


def subpixel_points(img: F64, uv_int: F64, config: ExtractionConfig, *, radius_px: float,
                    block: tuple[F64, F64, int, int] | None = None) -> tuple[F64, F64, float, NDArray[np.bool_]]:
    """The sub-pixel stage of ``config.method`` on the integer edge pixels ``uv_int`` (N, 2) of ``img``.

    ``du``: Zernike moments (eq. 12–25) with the edge-width correction, then (``config.profile_refine``)
    the per-point blurred-step fit of ``opnav.limb.edge_profile`` for a limb of curvature radius
    ``radius_px``; ``du-poly``/``du-gauss``: Du's comparison methods (§6) on the Prewitt magnitude,
    ``block`` = (F_h, F_v, u0, v0) of the block the candidates came from (computed here when None).
    Returns sub-pixel points (N, 2), outward normals (N, 2), the edge width σ used (px) and valid (N,).
    The photometric offset model (``opnav.limb.offset_model``) runs this same function on its patches.
    """
    size = config.zernike_size
    if config.method == "du":
        patches = gather_patches(img, uv_int, size)
        uv, normal, _, sigma, valid = zernike_subpixel(
            img, uv_int, size=size, blur_px=config.edge_blur_px, max_offset_px=config.max_offset_px, patches=patches
        )
        if config.profile_refine:
            d0 = np.einsum("ij,ij->i", uv - uv_int, normal)
            d, _, _, ok = refine_edges(patches[0], uv_int, normal, d0, sigma_px=sigma, radius_px=radius_px)
            uv = uv_int + d[:, None] * normal
            valid = valid & ok
        return uv, normal, sigma, valid
    fh, fv, u0, v0 = block if block is not None else (*prewitt(img), 0, 0)
    local = uv_int - np.array([u0, v0], dtype=np.float64)
    mag = np.hypot(fh, fv)
    refine = polynomial_subpixel if config.method == "du-poly" else gaussian_subpixel
    uv, valid = refine(mag, fh, fv, local, max_offset_px=config.max_offset_px)
    uv = uv + np.array([u0, v0], dtype=np.float64)
    normal = outward_normals(img, uv_int)
    sigma = estimate_blur_px(step_model(gather_patches(img, uv_int, size)[0], size), size)
    return uv, normal, sigma, valid


def extract_du(img: F64, camera: Camera, config: ExtractionConfig, *, sun_dir_cam=None, body: Body | None = None,
               R_cam_from_body=None, expected: ExpectedBody | None = None, integer_dn: bool = False,
               timings: dict[str, float]) -> ExtractionResult:
    """Methods ``du``/``du-poly``/``du-gauss`` on the validated image ``img`` (H, W) of
    :func:`opnav.limb.extraction.extract`, in its own dtype (each stage converts only what it reads);
    ``integer_dn``: the input was integer (noise floor 1/√12 DN)."""
    method = config.method
    t0 = time.perf_counter()
    seg = segment(img, config, expected=expected)
    timings["segmentation"] = 1e3 * (time.perf_counter() - t0)
    if not seg:
        return ExtractionResult.failed(method, seg, timings)
    u0, v0, u1, v1 = seg.bbox
    t0 = time.perf_counter()
    block = img[v0:v1, u0:u1]
    band_px = 2 + seg.scale
    band = hull_band(seg, band_px)  # the pseudo-edge stage keeps nothing outside it: candidates only there
    edges, fh, fv = edge_candidates(
        block, noise_dn=seg.noise_dn, frac=config.gradient_threshold, noise_k=config.gradient_noise_k, offset_uv=(u0, v0),
        within=band,
    )
    timings["edges"] = 1e3 * (time.perf_counter() - t0)
    t0 = time.perf_counter()
    half = max(config.zernike_size // 2, 1)
    pseudo = remove_pseudo_edges(
        img, camera, seg, edges, sun_dir_cam=sun_dir_cam, cos_min=config.sun_cos_min, probe_px=config.dark_probe_px,
        band_px=band_px, border_px=half + 2, band=band,
    )
    timings["pseudo_edges"] = 1e3 * (time.perf_counter() - t0)
    # integer images carry at least the rounding noise 1/√12 DN (a MAD of 0 on a flat 8-bit sky)
    noise = max(seg.noise_dn, 1.0 / np.sqrt(12.0)) if integer_dn else seg.noise_dn
    stages = {"segmentation": seg, "edges": edges, "pseudo_edges": pseudo, "noise_dn": noise}
    uv_int = edges.uv_px[pseudo.kept]
    if uv_int.shape[0] < MIN_FIT_POINTS:
        return ExtractionResult.failed(method, Failure(
            FailureCode.TOO_FEW_POINTS,
            f"{uv_int.shape[0]} limb edge points after pseudo-edge removal, the fit needs {MIN_FIT_POINTS}"), timings, **stages)

    t0 = time.perf_counter()
    uv, normal, sigma, valid = subpixel_points(img, uv_int, config, radius_px=float(np.sqrt(seg.blob_area_px / np.pi)),
                                               block=(fh, fv, u0, v0))
    uv, normal = uv[valid], normal[valid]
    points = limb_points(camera, img, uv, normal, blur_px=sigma, method=method, probe_px=config.dark_probe_px)
    timings["subpixel"] = 1e3 * (time.perf_counter() - t0)
    return fit_limb(method, camera, config, body, R_cam_from_body, points, timings, stages)


__all__ = ["extract_du", "subpixel_points"]
