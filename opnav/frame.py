"""The dataset's frame type: one exposure with calibration, attitude, Sun direction and (optional) truth.

This is what the simulator emits, what the MCAP writer stores and what the reader yields, so
synthetic runs, tests and real replays share one path.

Frames and conventions
----------------------
- ``inertial``: body-centred, axes of ICRF/J2000 equatorial; the spacecraft position is the
  vector from the body centre to the camera, m.
- ``body``: body-fixed axes (the ellipsoid's principal axes a, b, c along x, y, z).
- ``camera``: +z boresight, +x along +u (columns), +y along +v (rows).
- Quaternions are (x, y, z, w), scalar last (scipy's order); ``q_a_from_b`` rotates vectors
  from frame b into frame a: v_a = R(q_a_from_b) v_b.
- ``t_ns``: mid-exposure time, integer nanoseconds since the Unix epoch (UTC, leap seconds
  ignored, as MCAP log times are).
- Pixel coordinates in truth are ideal (distortion-free) pinhole pixels.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from opnav.camera import Camera

F64 = NDArray[np.float64]


def rotation_from_quat(q_xyzw: F64, *, what: str = "quaternion", tol: float = 1e-6) -> Rotation:
    """scipy Rotation from an (x, y, z, w) quaternion; rejects NaN and non-unit input with a clear error."""
    q = np.asarray(q_xyzw, dtype=np.float64)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise ValueError(f"{what}: expected 4 finite numbers (x, y, z, w), got {q.tolist()!r}")
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > tol:
        raise ValueError(f"{what}: quaternion is not unit (norm {norm:.9g})")
    return Rotation.from_quat(q)


@dataclass(frozen=True)
class StarTruth:
    """Background stars rendered into a frame: ideal-pixel centroids (N, 2), electrons (N,),
    inertial unit directions (N, 3) and visual magnitudes (N,)."""

    uv_px: F64
    flux_e: F64
    dir_inertial: F64
    magnitude: F64


@dataclass(frozen=True)
class FrameTruth:
    """Simulator truth for one frame.

    ``position_m``/``velocity_mps``: spacecraft relative to the body centre, inertial frame.
    ``q_inertial_from_cam``: true camera attitude.  ``body_center_cam_m``: body centre in the
    true camera frame.  ``center_px``: its projection.  ``limb_conic``: exact image conic of the
    limb (3×3, normalised, interior negative).  ``apparent_radius_rad``: geometric mean of the
    limb cone's principal half-angles.  ``crlb_center_cov_px2`` (2×2, px²) and
    ``crlb_radius_sigma_px``: Cramér–Rao bound of the projected centre (u, v) and 1σ bound of the
    limb's geometric-mean semi-axis, px, from the noise-free body image (``opnav.sim.crlb.body_bound``);
    None when not computed (real data, older files).
    """

    position_m: F64
    velocity_mps: F64
    q_inertial_from_cam: F64
    body_center_cam_m: F64
    center_px: F64
    limb_conic: F64
    apparent_radius_rad: float
    stars: StarTruth | None = None
    crlb_center_cov_px2: F64 | None = None
    crlb_radius_sigma_px: float | None = None


@dataclass(frozen=True)
class Frame:
    """One exposure.

    ``image``: (H, W) uint16 digital numbers.  ``q_inertial_from_cam``: the *measured* (stored,
    possibly erroneous) attitude.  ``q_inertial_from_body``: body orientation.
    ``sun_dir_inertial``: unit vector from the body centre towards the Sun.
    """

    index: int
    t_ns: int
    image: NDArray[np.uint16]
    camera: Camera
    exposure_s: float
    q_inertial_from_cam: F64
    q_inertial_from_body: F64
    sun_dir_inertial: F64
    truth: FrameTruth | None = None
    sun_distance_m: float = 0.0  # body centre to Sun, m; 0 when unknown

    @property
    def R_cam_from_inertial(self) -> F64:
        """Rotation matrix v_cam = R v_inertial from the measured attitude."""
        return Rotation.from_quat(self.q_inertial_from_cam).inv().as_matrix()

    @property
    def R_cam_from_body(self) -> F64:
        """Rotation matrix v_cam = R v_body from the measured attitude and the body orientation."""
        return (Rotation.from_quat(self.q_inertial_from_cam).inv() * Rotation.from_quat(self.q_inertial_from_body)).as_matrix()

    @property
    def sun_dir_cam(self) -> F64:
        """Sun direction (from the body) in the measured camera frame."""
        return self.R_cam_from_inertial @ np.asarray(self.sun_dir_inertial, dtype=np.float64)


@dataclass(frozen=True)
class DatasetInfo:
    """File-level metadata of a dataset.

    ``body``: catalogue name; ``radii_m`` and ``gm`` are stored too so a file is
    self-contained.  ``epoch_utc``: ISO-8601 UTC time of ``t_ns`` origin used by the scenario
    (informative; ``t_ns`` itself is absolute).  ``extra``: further string metadata.
    """

    body: str
    radii_m: tuple[float, float, float]
    gm: float
    scenario: str = ""
    seed: int = 0
    generator: str = ""
    epoch_utc: str = ""
    extra: dict[str, str] = field(default_factory=dict)


TRUTH_KIND_KEY = "truth.kind"
"""``DatasetInfo.extra`` key saying what the frames' truth is (``datasets/README.md``, "Truth provenance")."""
TRUTH_KIND_SIMULATOR = "simulator"
"""Exact truth the simulator rendered from; what a file without ``truth.kind`` has."""
TRUTH_KIND_REFERENCE = "reconstructed reference"
"""Geometry reconstructed from kernels, headers or a table: a reference with its own uncertainty."""
TRUTH_SIGMA_KEYS = ("truth.position_sigma_m", "truth.attitude_sigma_rad")
"""``extra`` keys of a reference's stated 1σ uncertainty (position, m; attitude, rad; or ``unstated``)."""


@dataclass(frozen=True)
class TruthProvenance:
    """What a dataset's errors are measured against: ``kind`` (simulator or reconstructed reference), the
    reference's ``source`` and its stated 1σ uncertainties (None when exact or unstated)."""

    kind: str
    source: str = ""
    position_sigma_m: float | None = None
    attitude_sigma_rad: float | None = None

    @property
    def against(self) -> str:
        """Two or three words for view titles: ``simulator truth`` or ``reconstructed reference``."""
        return "simulator truth" if self.kind == TRUTH_KIND_SIMULATOR else self.kind

    @property
    def label(self) -> str:
        """One line for reports and Rerun: ``simulator truth`` or ``reconstructed reference (SOURCE; σ …)``."""
        if self.kind == TRUTH_KIND_SIMULATOR:
            return "simulator truth"
        sigma = ", ".join(f"{name} {value:.3g} {unit}" for name, value, unit in
                          (("σ position", self.position_sigma_m, "m"), ("σ attitude", self.attitude_sigma_rad, "rad"))
                          if value is not None) or "uncertainty unstated"
        return f"{self.kind} ({self.source}; {sigma})" if self.source else f"{self.kind} ({sigma})"


def truth_provenance(info: DatasetInfo) -> TruthProvenance:
    """The dataset's truth provenance from ``info.extra``; files without ``truth.kind`` are simulator truth."""
    extra = info.extra

    def sigma(key: str) -> float | None:
        try:
            value = float(extra.get(key, "nan"))
        except ValueError:
            return None
        return value if np.isfinite(value) else None

    kind = extra.get(TRUTH_KIND_KEY, TRUTH_KIND_SIMULATOR)
    return TruthProvenance(kind, extra.get("truth.source", ""), *(sigma(k) for k in TRUTH_SIGMA_KEYS))
