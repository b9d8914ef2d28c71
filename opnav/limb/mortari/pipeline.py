"""Limb extraction by image derivative (Mortari, de Dilectis & Zanetti, *Position Estimation Using
Image Derivative*): extraction method ``mortari``.

Pipeline (each stage its own module, every stage result kept in :class:`MortariStages`):

    background level and rough size/centre of the bright body
    →  illumination class (full/gibbous/crescent/new) and p_i with the Sun direction (eq. 1–15,
       ``opnav.limb.mortari.illumination``)
    →  4-point derivative with one Richardson extrapolation (eq. 16–20, ``opnav.image.image_derivative``)
    →  top-gradient selection (pixels sorted by |∇I| in descending order, the first N kept)
       [+ Sun side: outward normal · projected Sun > ``sun_cos_min`` when partly lit]
    →  box-based outlier test (Fig. 8, ``opnav.limb.mortari.box_outliers``)
    →  RANSAC over non-repeating (Pyramid) triads (``opnav.limb.circle_fit``)
    →  Taubin circle (eq. 22–31); a fixed-shape ellipse instead when the limb is measurably not a
       circle (axis ratio and angle of the known body's predicted limb — the paper's Earth with
       known orientation — or of Halir–Flusser, eq. 32–38, ``opnav.limb.ellipse_fit``, on a long arc)
    →  CSF-LS: circular-sigmoid least squares on the intensities around the limb (``opnav.limb.mortari.sigmoid_fit``)
    →  limb points (below), each tested for body inside / space outside (the box test's red pixels)
    →  the standard fit/measurement of ``opnav.limb.fit.fit_limb`` (MSAC ellipse, with a body the
       shape-constrained refit, then ``conic_los``).

From CSF-LS to limb points
--------------------------
The CSF-LS centre and radius come from all limb pixels at once, so the errors of points sampled on
the fitted circle would be one common error, not the independent per-point errors the measurement
chain's covariance model (``opnav.measure.limb_noise`` eq. N1) assumes.  The points are therefore measured
one by one: the fitted curve is sampled every ``point_spacing_px`` over the arc the RANSAC inliers
cover (and, when partly lit, the Sun side), and at each sample the 5×5 patch of the nearest pixel is
fitted along the fitted curve's normal with a pixel-integrated Gaussian-blurred step of the CSF-LS
edge width (a 1-D sigmoid along the normal with curvature; ``opnav.limb.edge_profile.refine_edges``,
unknowns offset, step and background).  Each point then depends only on its own pixels; one point
per pixel (duplicates of a pixel are dropped), as NMS gives for ``du``.  ``step_dn`` is the fitted
step, ``blur_px`` the CSF-LS width without the pixel box.  The calibrated covariance model of these
points is :data:`MORTARI_NOISE`.

Choices where the paper is silent or its setting differs (``docs/results/mortari.md`` has the numbers):

- a 5×5 median image is used for the top-gradient selection and the box test only (``despeckle``:
  the paper's cropped Moon images have no star field; hot pixels and stars would take the N slots);
- the number N of top-gradient pixels scales with the expected lit-limb length (the paper's
  N = 1500 was for ≈ 400 px crops), and everything runs on the lit pixels' bounding box;
- the CSF-LS step may vary along the limb (``harmonics``, ``opnav.limb.mortari.sigmoid_fit``) and its pixel band
  is re-selected around the last fit (``csf_passes``): with the paper's constant step and one band
  around Taubin's circle the gibbous 60° centre is off by 1.1 px;
- the RANSAC inliers' angular coverage (and, when partly lit, the Sun side with ``sun_cos_min``)
  limits the CSF-LS band and the limb points, so the terminator and dark limb are never fitted.

Pixel convention: (u, v) = (column, row), centre of the top-left pixel at (0, 0).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from opnav.bodies import Body
from opnav.camera import Camera
from opnav.failure import Failure, FailureCode
from opnav.geometry import Ellipse, conic_to_ellipse, limb_conic
from opnav.image.gradient import EdgeCandidates, bilinear
from opnav.image.image_derivative import image_gradient
from opnav.image.noise import background_stats
from opnav.image.patches import gather_patches
from opnav.limb.circle_fit import Circle, RansacCircle, ransac_circle, taubin_circle
from opnav.limb.edge_profile import refine_edges
from opnav.limb.ellipse_fit import MIN_FIT_POINTS, halir_flusser, sampson_distance
from opnav.limb.fit import fit_limb
from opnav.limb.mortari.box_outliers import BoxFilterOptions, BoxFilterResult, box_filter
from opnav.limb.mortari.illumination import Illumination, illumination
from opnav.limb.mortari.options import MortariOptions
from opnav.limb.mortari.sigmoid_fit import SigmoidFit, fit_sigmoid
from opnav.limb.points import LimbPoints, ideal_pixels
from opnav.limb.pseudo_edge import PseudoEdgeRemoval, sun_direction_px
from opnav.limb.result import ExtractionResult
from opnav.limb.types import ExpectedBody, ExtractionConfig

F64 = NDArray[np.float64]

@dataclass(frozen=True)
class MortariStages:
    """Every stage of one ``mortari`` run (pixels (u, v); see the module note).

    ``illumination``: eq. 1–15 (None without a Sun direction).  ``radius_guess_px``/``center_guess_px``:
    the rough p_r and centre.  ``candidates``: top-gradient pixels (strongest first) with magnitude and
    direction.  ``sun_side``: (N,) candidates on the lit side.  ``box``: the box test over the
    candidates that passed the Sun test.  ``ransac``: over the box survivors.  ``selection``: the
    PseudoEdgeRemoval record over all candidates (kept = RANSAC inliers).  ``initial``: Taubin's circle,
    or the fixed-shape ellipse CSF-LS starts from (``MortariOptions.ellipse_min_axis_diff_px``).  ``sigmoid``: the CSF-LS fit.  ``limb_points``: the refined points.
    ``noise_dn``: background noise σ.
    """

    illumination: Illumination | None
    radius_guess_px: float
    center_guess_px: F64
    candidates: EdgeCandidates
    sun_side: NDArray[np.bool_]
    box: BoxFilterResult
    ransac: RansacCircle
    selection: PseudoEdgeRemoval
    initial: Circle | Ellipse
    sigmoid: SigmoidFit
    limb_points: LimbPoints
    noise_dn: float
    timings_ms: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class MortariStopped:
    """A ``mortari`` run that stopped at a stage (falsy): the ``failure``, the stages that ran
    (by name, as in :class:`MortariStages`) and their timings."""

    failure: Failure
    stages: dict = field(default_factory=dict)
    timings_ms: dict[str, float] = field(default_factory=dict)

    def __bool__(self) -> bool:
        return False


def _curve_samples(shape: Circle | Ellipse, spacing_px: float) -> tuple[F64, F64]:
    """Points (M, 2) on the fitted limb every ``spacing_px`` and their unit outward normals (M, 2)."""
    if isinstance(shape, Circle):
        n = max(int(np.ceil(2 * np.pi * shape.radius_px / spacing_px)), 8)
        phi = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
        nrm = np.column_stack([np.cos(phi), np.sin(phi)])
        return shape.center_px + shape.radius_px * nrm, nrm
    a, b = shape.semi_axes_px
    n = max(int(np.ceil(2 * np.pi * np.sqrt(0.5 * (a * a + b * b)) / spacing_px)), 8)
    uv = shape.points(n)
    C = shape.to_conic()
    g = (np.column_stack([uv, np.ones(n)]) @ C)[:, :2]  # ∇(xᵀCx)/2, outward for a negative interior
    return uv, g / np.linalg.norm(g, axis=1, keepdims=True)


def mean_radius_px(shape: Circle | Ellipse) -> float:
    """Radius of a circle, geometric-mean radius √(ab) of an ellipse, px."""
    return float(shape.radius_px if isinstance(shape, Circle) else np.sqrt(np.prod(shape.semi_axes_px)))


def _limb_shape(circle: Circle, inliers: F64, coverage: float, camera: Camera, body: Body | None,
                R_cam_from_body, options: MortariOptions) -> Circle | Ellipse:
    """Circle, or an ellipse of the predicted (body) or fitted (Halir–Flusser, eq. 32–38) axis ratio
    and angle centred on the circle with its geometric-mean radius (``MortariOptions.ellipse_min_axis_diff_px``)."""
    ell = None
    if body is not None:
        R = np.eye(3) if R_cam_from_body is None else np.asarray(R_cam_from_body, dtype=np.float64)
        los = camera.pixel_to_ray(circle.center_px[None])[0]
        rng = float(np.cbrt(np.prod(body.radii_m))) / np.sin(np.arctan(circle.radius_px / camera.fx))
        try:
            ell = conic_to_ellipse(limb_conic(camera, body.shape_matrix(R), rng * los))
        except ValueError:
            ell = None
    elif coverage >= options.ellipse_min_coverage and inliers.shape[0] >= 5:
        hf = halir_flusser(inliers)
        if isinstance(hf, np.ndarray):
            try:
                ell = conic_to_ellipse(hf)
            except ValueError:
                ell = None
    if ell is None or ell.semi_axes_px[0] - ell.semi_axes_px[1] <= options.ellipse_min_axis_diff_px:
        return circle
    g = circle.radius_px / float(np.sqrt(np.prod(ell.semi_axes_px)))
    return Ellipse(circle.center_px.copy(), ell.semi_axes_px * g, ell.angle_rad)


def _distance(shape: Circle | Ellipse, uv: F64) -> F64:
    """Signed distance (N,) of points from the limb curve, px (Sampson distance for an ellipse)."""
    return shape.distance(uv) if isinstance(shape, Circle) else sampson_distance(shape.to_conic(), uv)


def _band_pixels(shape: Circle | Ellipse, half_width_px: float, image_shape: tuple[int, int]) -> F64:
    """Pixel centres (M, 2) within ``half_width_px`` of the limb curve and inside the image: the band
    is drawn with ``cv2.circle``/``cv2.ellipse`` (sub-pixel, a little wider) on the curve's bounding box
    within the image, and then cut exactly (row-major order)."""
    sh = 4  # 1/16-px drawing precision
    thick = int(np.ceil(2 * half_width_px)) + 3
    reach = (shape.radius_px if isinstance(shape, Circle) else float(np.max(shape.semi_axes_px))) + thick
    (cu, cv), (h, w) = shape.center_px, image_shape
    u0, v0 = max(int(np.floor(cu - reach)), 0), max(int(np.floor(cv - reach)), 0)
    u1, v1 = min(int(np.ceil(cu + reach)) + 1, w), min(int(np.ceil(cv + reach)) + 1, h)
    if u1 <= u0 or v1 <= v0:
        return np.zeros((0, 2))
    mask = np.zeros((v1 - v0, u1 - u0), dtype=np.uint8)
    c = (int(round(cu * (1 << sh))) - (u0 << sh), int(round(cv * (1 << sh))) - (v0 << sh))
    if isinstance(shape, Circle):
        cv2.circle(mask, c, int(round(shape.radius_px * (1 << sh))), 1, thick, cv2.LINE_8, sh)
    else:
        axes = tuple(int(round(x * (1 << sh))) for x in shape.semi_axes_px)
        cv2.ellipse(mask, c, axes, float(np.degrees(shape.angle_rad)), 0.0, 360.0, 1, thick, cv2.LINE_8, sh)
    nz = cv2.findNonZero(mask)
    if nz is None:
        return np.zeros((0, 2))
    pix = nz.reshape(-1, 2).astype(np.float64) + np.array([u0, v0], dtype=np.float64)
    return pix[np.abs(_distance(shape, pix)) < half_width_px]


def _covered(angles: F64, ref_angles: F64, n_bins: int) -> NDArray[np.bool_]:
    """Which ``angles`` fall in an angular bin (of ``n_bins``) that holds at least one of ``ref_angles``."""
    def bin_of(a: F64) -> NDArray[np.intp]:
        return np.floor(np.mod(a, 2 * np.pi) * (n_bins / (2 * np.pi))).astype(np.intp) % n_bins

    occupied = np.zeros(n_bins, dtype=bool)
    occupied[bin_of(ref_angles)] = True
    return occupied[bin_of(angles)]


def mortari_stages(
    img: F64,
    camera: Camera,
    config: ExtractionConfig,
    *,
    sun_dir_cam=None,
    body: Body | None = None,
    R_cam_from_body=None,
    expected: ExpectedBody | None = None,
    integer_dn: bool = False,
) -> MortariStages | MortariStopped:
    """Run the Mortari stages on a validated float64 image (H, W) up to the refined limb points.

    ``integer_dn``: the image came as integers (the noise σ is then at least the rounding 1/√12 DN).
    Returns :class:`MortariStages`, or a falsy :class:`MortariStopped` naming the stage that stopped.
    """
    options = config.mortari
    timings: dict[str, float] = {}
    stages: dict = {}

    def fail(failure: Failure) -> MortariStopped:
        return MortariStopped(failure, stages, timings)

    t0 = time.perf_counter()
    bg, sigma, bright = background_stats(img, quantum=1.0 if integer_dn else None)  # integer DN: exact level counts
    noise = max(sigma, 1.0 / np.sqrt(12.0)) if integer_dn else sigma
    stages["noise_dn"] = noise
    contrast = bright - bg
    if contrast <= config.threshold_k * max(noise, 1e-300):
        return fail(Failure(FailureCode.NO_BODY, f"no contrast above the background (background {bg:.6g} DN, noise {noise:.3g} DN)"))
    dec = 2 if min(img.shape) >= 512 else 1  # the rough size and centre on every other pixel (speed)
    lit = cv2.morphologyEx((img[::dec, ::dec] > bg + 0.5 * contrast).astype(np.uint8), cv2.MORPH_OPEN,
                           np.ones((3, 3), np.uint8))
    mom = cv2.moments(lit, binaryImage=True)
    if mom["m00"] < 3:
        return fail(Failure(FailureCode.NO_BODY, "fewer than 3 pixels above half the contrast"))
    centre = dec * np.array([mom["m10"], mom["m01"]]) / mom["m00"]
    if expected is not None and expected.center_px is not None:
        centre = np.asarray(expected.center_px, dtype=np.float64)
    area_fraction = 1.0
    if sun_dir_cam is not None:
        cos_t = float(-np.asarray(sun_dir_cam) @ camera.pixel_to_ray(centre[None])[0] / np.linalg.norm(sun_dir_cam))
        area_fraction = max(0.5 * (1.0 + cos_t), 0.05)  # lit fraction of the disk, orthographic
    radius = float(dec * np.sqrt(mom["m00"] / (np.pi * area_fraction)))
    if expected is not None and expected.radius_px is not None:
        radius = float(expected.radius_px)
    illum = None
    if sun_dir_cam is not None:
        illum = illumination(camera.pixel_to_ray(centre[None])[0], sun_dir_cam, radius, camera.fx)
        if illum.phase == "new":
            return fail(Failure(FailureCode.NO_BODY, f"new phase (ϑ = {np.degrees(illum.theta_rad):.1f}°, lit extent p_i = 0)"))
    stages.update(illumination=illum, radius_guess_px=radius, center_guess_px=centre)
    # the work region: the lit pixels' bounding box with room for the box test and the stencil
    bx, by, bw, bh = (dec * x for x in cv2.boundingRect(lit))
    margin = 24 + dec
    h, w = img.shape
    cu0, cv0 = max(bx - margin, 0), max(by - margin, 0)
    cu1, cv1 = min(bx + bw + margin, w), min(by + bh + margin, h)
    crop = img[cv0:cv1, cu0:cu1]
    select = cv2.medianBlur(crop.astype(np.float32), 5).astype(np.float64) if options.despeckle else crop
    timings["background"] = 1e3 * (time.perf_counter() - t0)
    if min(select.shape) < 9:
        return fail(Failure(FailureCode.TOO_FEW_POINTS, f"the lit region ({select.shape[1]}×{select.shape[0]} px) is smaller than the stencil"))

    t0 = time.perf_counter()
    grad = image_gradient(select, richardson=options.richardson)  # eq. 16–20
    timings["gradient"] = 1e3 * (time.perf_counter() - t0)
    t0 = time.perf_counter()
    partial = illum is not None and not illum.full
    limb_len = (np.pi if partial else 2.0 * np.pi) * radius
    flat = grad.magnitude.ravel()
    nonzero = np.flatnonzero(flat > 0)  # flat sky and unlit body: many exact zeros, which slow argpartition 10×
    n_top = int(min(options.max_points, max(np.ceil(options.points_per_px * limb_len), 30), nonzero.size))
    top = nonzero[np.argpartition(flat[nonzero], nonzero.size - n_top)[nonzero.size - n_top:]] if n_top else nonzero
    top = top[np.argsort(-flat[top], kind="stable")]  # descending order
    v_i, u_i = np.divmod(top, select.shape[1])
    uv_crop = np.column_stack([u_i, v_i]).astype(np.float64)
    uv_c = uv_crop + np.array([cu0, cv0], dtype=np.float64)
    g = np.column_stack([grad.d_du.ravel()[top], grad.d_dv.ravel()[top]])
    cands = EdgeCandidates(uv_px=uv_c, magnitude=flat[top], direction_rad=np.arctan2(g[:, 1], g[:, 0]),
                           threshold=float(flat[top[-1]]) if top.size else float("nan"))
    stages["candidates"] = cands
    sun_side = np.ones(len(top), dtype=bool)
    sun_px = None
    if partial and len(top):
        outward = -g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)
        sun_side = np.einsum("ij,ij->i", outward, sun_direction_px(camera, uv_c, sun_dir_cam)) > config.sun_cos_min
        sun_px = sun_direction_px(camera, centre[None], sun_dir_cam)[0]
    stages["sun_side"] = sun_side
    timings["edges"] = 1e3 * (time.perf_counter() - t0)
    if sun_side.sum() < 3:
        return fail(Failure(FailureCode.TOO_FEW_POINTS, f"{int(sun_side.sum())} top-gradient pixels on the lit side, RANSAC needs 3"))

    t0 = time.perf_counter()
    box_opts = options.box or BoxFilterOptions(half_size_px=int(np.clip(np.floor(2.0 * np.sqrt(radius)), 3, 10)))
    idx_sun = np.flatnonzero(sun_side)
    box = box_filter(select, grad.magnitude, g[idx_sun], uv_crop[idx_sun], background_dn=bg,
                     noise_sigma=grad.noise_gain * noise, options=box_opts)
    stages["box"] = box
    timings["box_filter"] = 1e3 * (time.perf_counter() - t0)
    idx_box = idx_sun[box.kept]
    if idx_box.size < 3:
        return fail(Failure(FailureCode.TOO_FEW_POINTS, f"{idx_box.size} candidates passed the box test, RANSAC needs 3"))

    t0 = time.perf_counter()
    r_lo, r_hi = 0.5 * radius, 4.0 * radius  # admissible limb radii: half to 4× the lit area's radius
    ran = ransac_circle(uv_c[idx_box], n_tests=options.ransac_tests, d_min_px=options.ransac_d_min_px,
                        radius_range_px=(r_lo, r_hi))
    if not ran:
        return fail(ran)
    stages["ransac"] = ran
    kept = np.zeros(len(top), dtype=bool)
    kept[idx_box[ran.inliers]] = True
    counts = {"sun_side": int(np.count_nonzero(~sun_side)), **{f"box_{k}": v for k, v in box.reason_counts.items()},
              "ransac": int(np.count_nonzero(~ran.inliers))}
    stages["selection"] = PseudoEdgeRemoval(kept=kept, removed=~kept, sun_dir_px=sun_px, reason_counts=counts)
    inl = uv_c[kept]
    circle = taubin_circle(inl)  # eq. 22–31
    if not circle:
        return fail(circle)
    if not r_lo <= circle.radius_px <= r_hi:
        return fail(Failure(FailureCode.NOT_A_CIRCLE, f"Taubin radius {circle.radius_px:.4g} px of the RANSAC inliers is outside "
                    f"[{r_lo:.4g}, {r_hi:.4g}] px (half to 4× the lit area's radius)"))
    c0 = circle.center_px
    n_bins = int(np.clip(round(2 * np.pi * circle.radius_px / 4.0), 16, 720))  # ≈ 4 px of arc per bin
    ang_inl = np.arctan2(inl[:, 1] - c0[1], inl[:, 0] - c0[0])
    bin_centres = (np.arange(n_bins) + 0.5) * (2 * np.pi / n_bins)
    coverage = float(_covered(bin_centres, ang_inl, n_bins).mean())  # fraction of the limb's angle with inliers
    initial = _limb_shape(circle, inl, coverage, camera, body, R_cam_from_body, options)
    stages["initial"] = initial
    timings["ransac"] = 1e3 * (time.perf_counter() - t0)

    t0 = time.perf_counter()
    csf = None
    shape = initial
    for k in range(options.csf_passes):  # re-select the band around the last fit: a band off-centre biases S1
        pix = _band_pixels(shape, options.csf_half_width_px, img.shape)
        if k == 0:  # the first pass only brings the band onto the limb: every 4th pixel is enough (speed)
            pix = pix[::4]
        pix = pix[_covered(np.arctan2(pix[:, 1] - c0[1], pix[:, 0] - c0[0]), ang_inl, n_bins)]
        pu, pv = pix[:, 0].astype(np.intp), pix[:, 1].astype(np.intp)
        vals = img[pv, pu]
        if options.despeckle:  # pixels the median changes a lot are stars or hot pixels
            in_crop = (pu >= cu0) & (pu < cu1) & (pv >= cv0) & (pv < cv1)
            med = np.where(in_crop, select[np.clip(pv - cv0, 0, select.shape[0] - 1),
                                           np.clip(pu - cu0, 0, select.shape[1] - 1)], vals)
            clean = np.abs(vals - med) <= max(6.0 * noise, options.spot_fraction * contrast)
            pix, vals = pix[clean], vals[clean]
        csf = fit_sigmoid(pix, vals, shape, profile=options.profile, harmonics=options.harmonics)
        if not csf:
            break
        moved = float(np.max(np.abs(_distance(shape, _curve_samples(csf.shape, 8.0)[0]))))
        shape = csf.shape
        if k > 0 and moved < options.csf_tolerance_px:
            break
    timings["csf_ls"] = 1e3 * (time.perf_counter() - t0)
    if not csf:
        return fail(csf)
    if not r_lo <= mean_radius_px(csf.shape) <= r_hi:
        return fail(Failure(FailureCode.NOT_A_CIRCLE, f"CSF-LS radius {mean_radius_px(csf.shape):.4g} px is outside [{r_lo:.4g}, {r_hi:.4g}] px"))
    stages["sigmoid"] = csf

    t0 = time.perf_counter()
    q, nrm = _curve_samples(csf.shape, options.point_spacing_px)
    c1 = csf.shape.center_px
    # the arc the RANSAC inliers cover (on a crescent the whole Sun-side arc reaches into the cusps, where the
    # photometric offset grows: centre error 0.14 px instead of 0.10 on crescent_120)
    keep = _covered(np.arctan2(q[:, 1] - c1[1], q[:, 0] - c1[0]), ang_inl, n_bins) & camera.in_image(q, margin=3.0)
    if partial:
        keep &= np.einsum("ij,ij->i", nrm, sun_direction_px(camera, q, sun_dir_cam)) > config.sun_cos_min
    q, nrm = q[keep], nrm[keep]
    q_int = np.rint(q)
    _, first = np.unique(q_int[:, 1] * (img.shape[1] + 1.0) + q_int[:, 0], return_index=True)  # one point per pixel
    first = np.sort(first)
    q, nrm, q_int = q[first], nrm[first], q_int[first]
    if q.shape[0] < MIN_FIT_POINTS:
        return fail(Failure(FailureCode.TOO_FEW_POINTS, f"{q.shape[0]} limb samples on the covered, lit arc, the fit needs {MIN_FIT_POINTS}"))
    patches, inside = gather_patches(img, q_int, 5)
    d0 = np.einsum("ij,ij->i", q - q_int, nrm)
    blur = float(np.sqrt(max(csf.edge_sigma_px**2 - 1.0 / 12.0, 0.0)))  # the pixel box is in eq. 2 of edge_profile
    radius_c = mean_radius_px(csf.shape)
    d, step, _, ok = refine_edges(patches, q_int, nrm, d0, sigma_px=blur, radius_px=radius_c,
                                  max_shift_px=options.max_shift_px)
    ok &= inside & (step > options.min_step_fraction * csf.step_dn) & (step > 6.0 * noise)
    uv_all = q_int + d[:, None] * nrm
    # body-to-space test at the refined point (the box test's red pixels, with the CSF-LS step): drops points
    # that locked onto an albedo edge near the limb (textured Jupiter scene: centre error 0.25 → 0.04 px)
    probe = config.dark_probe_px
    inner = bilinear(img, uv_all[:, 0] - probe * nrm[:, 0], uv_all[:, 1] - probe * nrm[:, 1]) - bg
    outer = bilinear(img, uv_all[:, 0] + probe * nrm[:, 0], uv_all[:, 1] + probe * nrm[:, 1]) - bg
    ok &= (inner > options.probe_inside_fraction * csf.step_dn) & (outer < options.probe_outside_fraction * csf.step_dn)
    uv = uv_all[ok]
    points = LimbPoints(uv_px=uv, uv_ideal_px=ideal_pixels(camera, uv), normal=nrm[ok], step_dn=step[ok],
                        blur_px=np.full(int(ok.sum()), blur), method="mortari")
    timings["subpixel"] = 1e3 * (time.perf_counter() - t0)
    return MortariStages(illum, radius, centre, cands, sun_side, box, ran, stages["selection"], initial, csf, points,
                         noise, timings)


def extract_mortari(
    img: F64,
    camera: Camera,
    config: ExtractionConfig,
    *,
    sun_dir_cam=None,
    body: Body | None = None,
    R_cam_from_body=None,
    expected: ExpectedBody | None = None,
    integer_dn: bool = False,
    timings: dict[str, float] | None = None,
) -> ExtractionResult:
    """The ``mortari`` method (options ``config.mortari``): :func:`mortari_stages`, then the shared fit
    and measurement (``opnav.limb.fit.fit_limb``: MSAC ellipse, shape-constrained refit with a body, ``conic_los``).

    ``img`` is the validated float64 image of :func:`opnav.limb.extraction.extract` (which calls this for
    ``ExtractionConfig(method="mortari")``); ``timings`` are the ones collected so far.
    """
    timings = {} if timings is None else timings
    st = mortari_stages(img, camera, config, sun_dir_cam=sun_dir_cam, body=body, R_cam_from_body=R_cam_from_body,
                        expected=expected, integer_dn=integer_dn)
    timings.update(st.timings_ms)
    if not st:
        s = st.stages
        return ExtractionResult.failed("mortari", st.failure, timings, edges=s.get("candidates"),
                                       pseudo_edges=s.get("selection"), noise_dn=s.get("noise_dn", float("nan")))
    stage_kw = {"edges": st.candidates, "pseudo_edges": st.selection, "noise_dn": st.noise_dn}
    n = st.limb_points.uv_px.shape[0]
    if n < MIN_FIT_POINTS:
        return ExtractionResult.failed("mortari", Failure(
            FailureCode.TOO_FEW_POINTS, f"{n} refined limb points, the fit needs {MIN_FIT_POINTS}"),
            timings, limb_points=st.limb_points, **stage_kw)
    return fit_limb("mortari", camera, config, body, R_cam_from_body, st.limb_points, timings, stage_kw)


__all__ = ["MortariStages", "MortariStopped", "extract_mortari", "mortari_stages"]
