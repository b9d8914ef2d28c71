"""The PSF of a camera from a few frames of a sequence, solved once and used for every frame.

The photometric limb-offset model needs the Gaussian PSF σ; without a stated one it is solved from the
edge width each image shows (``opnav.limb.offset_model.estimate_psf``), about a fifth of the correction's
cost.  The PSF is a property of the camera, not of the frame, so a sequence needs it once: this module
combines the per-frame solves of the first frames of a sequence into one σ.

Combination: the weighted median of the per-frame σ with weights the number of limb points each solve
used (the solve's noise falls as 1/√n, and a median keeps one odd frame — a cosmic ray on the limb, a
cut disk — from moving it).  On the simulated Mars flyby (true σ 1.0 px) single-frame solves scatter
0.92–1.07 px, lower on the smallest disks (``docs/results/photometric.md``, Cost).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

CALIBRATION_FRAMES = 4
"""Frames whose PSF solves are combined (the first ones of the sequence with a corrected limb)."""
CALIBRATION_SCAN = 16
"""Frames read at most while looking for them."""


@dataclass(frozen=True)
class PsfCalibration:
    """The PSF σ (px) of a sequence and where it came from: the frame indices, their own solves (px)
    and the limb points each used."""

    sigma_px: float
    frames: tuple[int, ...]
    per_frame_px: tuple[float, ...]
    points: tuple[int, ...]

    def as_dict(self) -> dict:
        return {"sigma_px": self.sigma_px, "frames": list(self.frames), "per_frame_px": list(self.per_frame_px),
                "points": list(self.points)}


def combine_psf(frames: Sequence[int], sigma_px: Sequence[float], points: Sequence[int]) -> PsfCalibration:
    """The weighted median (weights ``points``) of per-frame PSF solves ``sigma_px`` of ``frames``.

    The weighted median is the smallest σ at which the cumulative weight of the sorted solves reaches half
    the total.  ValueError for no frames, lengths that differ, a σ that is not finite and > 0 or a weight < 1.
    """
    s = np.asarray(sigma_px, dtype=np.float64)
    w = np.asarray(points, dtype=np.float64)
    if s.size == 0 or s.shape != w.shape or len(frames) != s.size:
        raise ValueError(f"combine_psf needs one σ and one point count per frame, got {len(frames)} frames, "
                         f"{s.size} σ and {w.size} counts")
    if not (np.all(np.isfinite(s)) and np.all(s > 0)):
        raise ValueError(f"combine_psf: every PSF σ must be finite and > 0, got {s.tolist()}")
    if not np.all(w >= 1):
        raise ValueError(f"combine_psf: every point count must be >= 1, got {w.tolist()}")
    order = np.argsort(s, kind="stable")
    k = int(np.searchsorted(np.cumsum(w[order]), 0.5 * w.sum()))
    return PsfCalibration(float(s[order][k]), tuple(int(f) for f in frames), tuple(float(v) for v in s),
                          tuple(int(v) for v in w))


__all__ = ["CALIBRATION_FRAMES", "CALIBRATION_SCAN", "PsfCalibration", "combine_psf"]
