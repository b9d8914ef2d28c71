"""Limb extraction: one entry point, :func:`extract`, that validates the image and runs a method.

Methods (``ExtractionConfig.method``, each in its own subpackage; all end in the shared fit of
``opnav.limb.fit`` — MSAC ellipse, with a known body the body-constrained refit, and the
perspective-exact LOS/position of ``opnav.limb.conic_los``):

- ``du`` (Du et al. 2016, ``opnav.limb.du``): Prewitt + NMS, Sun-side pseudo-edge removal, Zernike
  sub-pixel edges with an edge-width correction and a per-point blurred-step refinement;
  ``du-poly`` / ``du-gauss``: the same with Du's comparison sub-pixel methods;
- ``mortari`` (Mortari, de Dilectis & Zanetti, ``opnav.limb.mortari``): image derivative with
  Richardson extrapolation, box outliers, RANSAC + Taubin circle, circular-sigmoid least squares;
- ``zhang`` (Zhang et al. 2019, ``opnav.limb.zhang``): ring filter, second-directional-derivative
  classification, 1-D energy-deviation sub-pixel edges;
- ``canny``: the baseline a user tries first (``opnav.limb.canny``).

Every method's result then carries the image's saturation (level given by ``ExtractionConfig.saturation_dn`` or
detected) and flags the limb points that see a saturated pixel (``opnav.limb.saturated_points``).

The photometric limb-offset correction needs a reflectance model and the simulator's renderer, so it
is a measurement-stage step: ``opnav.measure.limb_offset.correct_extraction``.
Pixel convention: (u, v) = (column, row), centre of the top-left pixel at (0, 0).
Measured accuracy and speed: ``docs/results/extraction.md``.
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
from opnav.limb.canny import extract_canny
from opnav.limb.du.pipeline import extract_du
from opnav.limb.mortari.pipeline import extract_mortari
from opnav.limb.result import ExtractionResult
from opnav.limb.saturated_points import assess_saturation
from opnav.limb.types import ExpectedBody, ExtractionConfig
from opnav.limb.zhang.pipeline import extract_zhang

_CV_MINMAX_DTYPES = tuple(np.dtype(t) for t in (np.uint8, np.int8, np.uint16, np.int16, np.int32, np.float32, np.float64))


def _validate(image, camera) -> NDArray | Failure:
    """The image as an array, if valid (its own dtype, 64-bit integers as float64: no full-image copy
    otherwise), or the :class:`Failure` that says why it is not one."""
    arr = np.asarray(image)
    if arr.dtype.kind not in "uif":
        return Failure(FailureCode.INVALID_IMAGE, f"image dtype {arr.dtype} is not an integer or float type")
    if arr.ndim != 2:
        return Failure(FailureCode.INVALID_IMAGE, f"image must be 2-D (H, W) monochrome, got shape {arr.shape}")
    if arr.shape != (camera.height, camera.width):
        return Failure(FailureCode.INVALID_IMAGE, f"image shape {arr.shape} does not match the camera's {camera.height}x{camera.width} (H x W)")
    if arr.dtype not in _CV_MINMAX_DTYPES:  # float16, 64-bit integers: OpenCV takes them as float64
        arr = arr.astype(np.float64)
    if arr.dtype.kind == "f" and not cv2.checkRange(arr)[0]:
        bad = ~np.isfinite(arr)
        return Failure(FailureCode.INVALID_IMAGE, f"image contains {int(bad.sum())} NaN or infinite pixels")
    lo, hi, _, _ = cv2.minMaxLoc(arr)
    if hi <= lo:
        return Failure(FailureCode.NO_BODY, f"the image is uniform ({lo:.6g} DN): blank or saturated")
    return arr


_NATIVE_DTYPE = {"du", "du-poly", "du-gauss", "zhang"}  # methods that take the image in its own dtype; the others a float64 copy
_METHODS = {"du": extract_du, "du-poly": extract_du, "du-gauss": extract_du, "mortari": extract_mortari,
            "zhang": extract_zhang}


def extract(
    image,
    camera: Camera,
    config: ExtractionConfig | None = None,
    *,
    sun_dir_cam=None,
    body: Body | None = None,
    R_cam_from_body=None,
    expected: ExpectedBody | None = None,
) -> ExtractionResult:
    """Extract the limb of one body from one image and measure its LOS, centre and size.

    Parameters
    ----------
    image : array_like (H, W), integer or float DN
        Monochrome image matching ``camera`` (H = camera.height, W = camera.width).
    camera : Camera
    config : ExtractionConfig, optional
        Method and knobs; default ``ExtractionConfig()`` (method ``du``).
    sun_dir_cam : array_like (3,), optional
        Unit vector from the body towards the Sun, camera frame (enables eq. 10–11).
    body : Body, optional
        Target shape; gives the position and range, and the exact triaxial LOS.
    R_cam_from_body : array_like (3, 3), optional
        Body orientation (v_cam = R v_body); identity when omitted.
    expected : ExpectedBody, optional
        Prior centre/radius to pick the target among several blobs.

    Returns
    -------
    ExtractionResult
        ``status`` "ok", or a :class:`~opnav.failure.FailureCode` value (``invalid_image``, ``no_body``,
        ``body_exceeds_image``, ``too_few_points``, ``too_few_inliers``, ``not_an_ellipse``,
        ``degenerate_points``, …) with a reason.
        A readable image never raises; a bad ``config``/``camera`` type does.
    """
    config = ExtractionConfig() if config is None else config
    if not isinstance(config, ExtractionConfig):
        raise ValueError(f"config must be an ExtractionConfig, got {type(config).__name__}")
    if not isinstance(camera, Camera):
        raise ValueError(f"camera must be an opnav.camera.Camera, got {type(camera).__name__}")
    if sun_dir_cam is not None:
        sun_dir_cam = np.asarray(sun_dir_cam, dtype=np.float64)
        if sun_dir_cam.shape != (3,) or not np.all(np.isfinite(sun_dir_cam)) or np.linalg.norm(sun_dir_cam) == 0:
            raise ValueError(f"sun_dir_cam must be a finite non-zero 3-vector, got {sun_dir_cam.tolist()!r}")
    method = config.method
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    img = _validate(image, camera)
    if isinstance(img, Failure):
        timings["validate"] = 1e3 * (time.perf_counter() - t0)
        return ExtractionResult.failed(method, img, timings)
    integer_dn = np.asarray(image).dtype.kind in "ui"
    if method not in _NATIVE_DTYPE:
        img = img.astype(np.float64)
    timings["validate"] = 1e3 * (time.perf_counter() - t0)
    if method == "canny":
        result = extract_canny(img, camera, config, body, R_cam_from_body, timings, integer_dn=integer_dn)
    else:
        result = _METHODS[method](img, camera, config, sun_dir_cam=sun_dir_cam, body=body, R_cam_from_body=R_cam_from_body,
                                  expected=expected, integer_dn=integer_dn, timings=timings)
    t0 = time.perf_counter()
    result = assess_saturation(result, img, camera, config, body=body, R_cam_from_body=R_cam_from_body, integer_dn=integer_dn)
    result.timings_ms["saturation"] = 1e3 * (time.perf_counter() - t0)
    return result


@dataclass(frozen=True)
class LimbExtractor:
    """The pipeline object: holds a config and runs :func:`extract` with it (no state between calls)."""

    config: ExtractionConfig = field(default_factory=ExtractionConfig)

    def __call__(self, image, camera: Camera, *, sun_dir_cam=None, body: Body | None = None, R_cam_from_body=None,
                 expected: ExpectedBody | None = None) -> ExtractionResult:
        return extract(image, camera, self.config, sun_dir_cam=sun_dir_cam, body=body, R_cam_from_body=R_cam_from_body,
                       expected=expected)


__all__ = ["LimbExtractor", "extract"]
