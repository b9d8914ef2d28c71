"""Consistency of a frame's stored truth (dataset card v1.1, "Consistent truth").

The truth of one exposure is over-determined: the true attitude and position, the body's radii and
orientation and the calibration fix the body centre in the camera frame, its projection, the limb
conic and the apparent radius.  :func:`truth_problems` recomputes them (``opnav.geometry.limb_truth``)
and names every stored value that disagrees by more than the card's tolerance.
"""

from __future__ import annotations

import numpy as np

from opnav.camera import Camera
from opnav.frame import FrameTruth, rotation_from_quat
from opnav.geometry import conic_to_ellipse, limb_truth

BODY_CENTER_REL_TOL = 1e-6  # of the range
CENTER_PX_TOL = 1e-3  # px
CONIC_TOL = 1e-6  # Frobenius norm of the difference of the normalised conics
ELLIPSE_PX_TOL = 1e-3  # px, centre and semi-axes of the conic's ellipse
RADIUS_REL_TOL = 1e-6
NORM_TOL = 1e-9


def truth_problems(truth: FrameTruth, camera: Camera, q_inertial_from_body: np.ndarray, radii_m: tuple[float, float, float]) -> list[str]:
    """Why the stored truth is inconsistent (empty when it is consistent)."""
    R_cam = rotation_from_quat(truth.q_inertial_from_cam, what="truth rotation").as_matrix()
    R_body = rotation_from_quat(q_inertial_from_body, what="body orientation").as_matrix()
    position = np.asarray(truth.position_m, dtype=np.float64)
    expected_center_cam = R_cam.T @ -position
    rng = float(np.linalg.norm(position))
    problems = []
    stored = np.asarray(truth.body_center_cam_m, dtype=np.float64)
    miss = float(np.linalg.norm(stored - expected_center_cam))
    if not np.isfinite(miss) or miss > BODY_CENTER_REL_TOL * rng:
        problems.append(f"body_center_cam_m is {miss:.6g} m from −R(q_true)ᵀ·position_m (tolerance {BODY_CENTER_REL_TOL:g} of the range)")
    if not stored[2] > 0:
        return problems + ["body_center_cam_m is not in front of the camera (z ≤ 0)"]
    projected = (camera.K @ (stored / stored[2]))[:2]
    miss_px = float(np.linalg.norm(np.asarray(truth.center_px, dtype=np.float64) - projected))
    if not miss_px <= CENTER_PX_TOL:
        problems.append(f"center_px is {miss_px:.6g} px from the pinhole projection of body_center_cam_m (tolerance {CENTER_PX_TOL:g} px)")
    try:
        exact = limb_truth(camera, radii_m, R_cam.T @ R_body, expected_center_cam)
    except ValueError as exc:
        return problems + [f"the truth geometry has no limb ({exc})"]
    C = np.asarray(truth.limb_conic, dtype=np.float64)
    norm = float(np.linalg.norm(C))
    if not (abs(norm - 1.0) <= NORM_TOL and np.allclose(C, C.T, rtol=0, atol=NORM_TOL)):
        problems.append(f"limb_conic is not normalised (symmetric, Frobenius norm 1; its norm is {norm:.12g})")
    elif np.trace(C[:2, :2]) < 0:
        problems.append("limb_conic has the wrong sign (its upper-left 2×2 block must have a positive trace: negative inside the limb)")
    elif np.linalg.norm(C - exact.conic) > CONIC_TOL or not _same_ellipse(C, exact.conic):
        problems.append(f"limb_conic differs from the limb of the body seen from the true pose (by {np.linalg.norm(C - exact.conic):.3g}, "
                        f"tolerance {CONIC_TOL:g}, or its ellipse by more than {ELLIPSE_PX_TOL:g} px)")
    rel = abs(truth.apparent_radius_rad - exact.apparent_radius_rad) / exact.apparent_radius_rad
    if not rel <= RADIUS_REL_TOL:
        problems.append(f"apparent_radius_rad {truth.apparent_radius_rad!r} differs from the cone's geometric-mean half-angle "
                        f"{exact.apparent_radius_rad!r} (relative {rel:.3g}, tolerance {RADIUS_REL_TOL:g})")
    return problems


def _same_ellipse(a: np.ndarray, b: np.ndarray) -> bool:
    try:
        ea, eb = conic_to_ellipse(a), conic_to_ellipse(b)
    except (ValueError, np.linalg.LinAlgError):
        return False
    d = np.r_[ea.center_px - eb.center_px, ea.semi_axes_px - eb.semi_axes_px]
    return bool(np.all(np.isfinite(d)) and np.max(np.abs(d)) <= ELLIPSE_PX_TOL)
