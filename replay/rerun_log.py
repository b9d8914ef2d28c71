"""Rerun logging of a replay: one function per stage record, a default blueprint, no global state.

Every function takes an explicit ``rr.RecordingStream`` (tests run in-process and in parallel).

Entity tree
-----------
``/world`` — 3D, body-centred inertial frame (ICRF axes), **km** (Rerun stores 3D data as float32:
km keeps ~1 m resolution out to 10⁴ km, so precise errors are logged as float64 scalars instead)::

    /world/body                 Ellipsoids3D (static half-sizes) under a per-frame body rotation
    /world/trajectory/true      LineStrips3D, the whole true trajectory (static, logged at the end)
    /world/trajectory/estimate  LineStrips3D, the filter's posterior positions (static, at the end)
    /world/truth/position       Points3D, true spacecraft position per frame
    /world/estimate/position    Points3D, EKF posterior position per frame
    /world/estimate/covariance  Ellipsoids3D, 3σ position covariance ellipsoid per frame
    /world/los                  Arrows3D, measured LOS ray from the camera to the measured range
    /world/camera               Transform3D: true position, measured attitude (the frustum)
    /world/camera/image         Pinhole (static) + Image (16-bit, lossless) — the 2D view's origin

``/world/camera/image/...`` — 2D overlays in image pixels (u, v)::

    segmentation   Boxes2D, the image block of the chosen blob
    edges          Points2D, candidate edge pixels kept;  pseudo_edges  Points2D, removed ones
    limb/points    Points2D, sub-pixel limb points coloured by signed residual to the fit
    limb/outliers  Points2D, MSAC outliers
    conic/fit      LineStrips2D, fitted limb conic;  conic/true  LineStrips2D, exact truth conic
    center/measured, center/true   Points2D;  stars/true  Points2D
    stars/matched, stars/unmatched Points2D, detected stars (``--attitude stars``) identified or not

Float64 ``Scalars`` per frame (several series on one entity where they share a plot, which keeps
the chunk count and thus the recording's footer small)::

    /errors/center            [Δu, Δv] px            /errors/los/los, /errors/los/radius   rad
    /errors/center/crlb       σ_CRLB px (√tr of the truth's Cramér–Rao bound; simulated data only)
    /errors/position/<axis>   [error, +3σ, −3σ] m for axis along, cross1, cross2;  /errors/position/norm
    /errors/velocity/<axis>   [error, +3σ, −3σ] m/s, the same axes (along-range = body → spacecraft,
                              cross-range 1 ⊥ range and inertial +z, cross-range 2 completes the triad)
    /errors/horizon/<axis>    [error, +3σ, −3σ] m: the horizon measurement's position against its reported σ
    /filter/innovation/<k>    [z − h(x⁻), +3√S, −3√S] per measurement component (units of the model)
    /errors/attitude/stars, /errors/attitude/stored   [δθx, δθy, δθz] rad, camera frame (``--attitude stars``)
    /filter/nis [NIS, χ² 2.5 %, χ² 97.5 % of its dof], /filter/nees [NEES (position), χ²₃ 2.5 %, 97.5 %]
    /filter/limb_nis (the measurement's limb-point NIS)
    /timing/stages            [decode, extraction, measurement, filter] ms;  /timing/logging

``/log`` — TextLog, one line per frame (status, errors, NIS; the reason of a frame not measured) and file damage;
``/dataset`` — static metadata text.

Timelines: ``frame`` (sequence = frame index) and ``time`` (timestamp = mid-exposure t_ns).
Conics and points are drawn in *image* pixels: ideal-pixel curves are mapped through the
camera's distortion so they sit on the raw image.
"""

from __future__ import annotations

import datetime
import time
from array import array
from functools import lru_cache

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from opnav.bodies import Body
from opnav.camera import Camera
from opnav.frame import DatasetInfo, Frame, truth_provenance
from opnav.geometry import conic_to_ellipse
from opnav.limb.ellipse_fit import sampson_distance
from opnav.limb.points import ALBEDO_MODELS
from opnav.limb.result import ExtractionResult
from opnav.measure.measurement import Measurement

from filter.ekf import FilterStep

from opnav.stats import mean_chi2_band
from replay.stages import innovation_components
from replay.harness import INNOVATION_SLOTS, AttitudeUsed, FrameRecord, FrameRow
from replay.rerun_columns import DEFAULT_FRAMES, ColumnBatcher

F64 = NDArray[np.float64]
KM = 1e-3

IMAGE = "/world/camera/image"
POSITION_AXES = ("along", "cross1", "cross2")
TIMED_STAGES = ("decode", "extraction", "measurement", "filter")
COLORS = {
    "edges": (90, 170, 255),
    "pseudo_edges": (255, 140, 0),
    "outliers": (255, 40, 40),
    "fit": (0, 255, 120),
    "true": (255, 255, 0),
    "measured": (0, 255, 120),
    "stars": (200, 120, 255),
    "estimate": (0, 200, 255),
    "stars_matched": (0, 255, 120),
    "stars_unmatched": (150, 150, 150),
    "saturated": (255, 0, 255),
}


def batcher_config(*, live: bool) -> rr.ChunkBatcherConfig:
    """Rerun's default batching (200 ms / 2 MiB chunks) for live viewers; 5 s / 16 MiB chunks for files.

    The ``.rrd`` footer keeps one manifest entry per chunk in memory until the file is closed, and
    the batcher cuts one chunk per entity per flush: at the default tick a long replay's memory
    grows by ~100 KiB per frame, at 5 s by ~8 KiB (``scripts/bench_replay.py memory``,
    ``docs/results/replay.md``).  Larger chunks also compress better.  The per-frame entities of
    :class:`RecordLogger` bypass it (``replay.rerun_columns``: one chunk per entity per 500 frames);
    what still goes through it is the static data and the end-of-replay messages.
    """
    config = rr.ChunkBatcherConfig.DEFAULT()
    if not live:
        config.flush_tick = datetime.timedelta(seconds=5.0)
        config.flush_num_bytes = 16 << 20
    return config


def new_recording(application_id: str, *, recording_id: str | None = None, live: bool = False) -> rr.RecordingStream:
    """A recording stream that is not the global default (explicit use only); ``live`` for a viewer sink."""
    return rr.RecordingStream(
        application_id, recording_id=recording_id, make_default=False, make_thread_default=False,
        batcher_config=batcher_config(live=live),
    )  # fmt: skip


WHOLE_PASS = rrb.VisibleTimeRange("time", start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite())
"""Every time-series view queries the whole pass (on the ``time`` timeline, and ``frame`` likewise)."""

PLOTS = (
    ("/errors/center", "centre error (px)"),
    ("/errors/position", "position error (m)"),
    ("/errors/velocity", "velocity error (m/s)"),
    ("/filter/innovation", "innovation (±3√S)"),
    ("/filter", "NIS / NEES (χ² 95 %)"),
    ("/errors/horizon", "horizon position (m)"),
    ("/errors/los", "LOS / radius (rad)"),
    ("/errors/attitude", "attitude (rad)"),
)
"""The time-series views of the default blueprint, (origin, title), in its grid order."""


def time_series(origin: str, name: str, contents: str | list[str] = "$origin/**") -> rrb.TimeSeriesView:
    """A time-series view whose x axis always shows the whole pass.

    Rerun's default x range follows the time cursor (about one minute around it on a timestamp
    timeline, so a 9.7 h pass at 555 s cadence showed one flat segment); here both the queried
    range and the axis' view range are unbounded, and the legend sits in the top-left corner.
    """
    whole = rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite())
    frames = rrb.VisibleTimeRange("frame", start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite())
    return rrb.TimeSeriesView(
        origin=origin, contents=contents, name=name, time_ranges=[WHOLE_PASS, frames],
        axis_x=rrb.TimeAxis(view_range=whole), plot_legend=rrb.PlotLegend(corner="LeftTop"),
    )  # fmt: skip


def eye_on(body_radius_m: float, positions_m: F64) -> rrb.EyeControls3D:
    """An orbital eye that sees the body and the whole trajectory (``positions_m`` (N, 3), m, body-centred).

    It looks at the centre of their bounding box, from 2.5 × their extent, along the direction in
    which the points spread least (the normal of the trajectory's best plane, by SVD), tilted 25°
    so that a straight approach leg is not seen end-on; with no points, from 8 body radii.
    """
    p = np.vstack([np.zeros((1, 3)), np.asarray(positions_m, dtype=np.float64).reshape(-1, 3)])
    centre = 0.5 * (p.min(axis=0) + p.max(axis=0))
    extent = max(float(np.linalg.norm(p - centre, axis=1).max()), 4.0 * body_radius_m)
    _, _, vt = np.linalg.svd(p - p.mean(axis=0))
    normal, spread = vt[2], vt[0]
    direction = np.cos(np.radians(25)) * normal + np.sin(np.radians(25)) * np.cross(normal, spread)
    return rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, look_target=centre * KM, position=(centre + 2.5 * extent * direction) * KM,
                             eye_up=spread)  # fmt: skip


def blueprint(eye: rrb.EyeControls3D | None = None, against: str = "simulator truth") -> rrb.Blueprint:
    """Default layout: image, 3D view (``eye``: :func:`eye_on`) and the frame log on top; below, a grid of
    every time-series plot over the whole pass (:data:`PLOTS`); the time panel on the ``time`` timeline.
    The error views' names say what the errors are against (``opnav.frame.TruthProvenance.kind``: simulator
    truth or a reconstructed reference).

    The plots sit side by side rather than in tabs so that each is seen at once (and the browser
    test checks each one spans the pass).  The stage times, the photometric correction's series and the
    dataset's description are tabs beside the frame log.
    """
    plots = [time_series(origin, f"{name} vs {against}" if origin.startswith("/errors") else name) for origin, name in PLOTS]
    plots[4] = time_series("/filter", PLOTS[4][1], contents=["/filter/nis/**", "/filter/nees/**", "/filter/limb_nis"])
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial2DView(origin=IMAGE, name="image"),
                rrb.Spatial3DView(origin="/world", name="3D (km): body, camera, trajectory", eye_controls=eye),
                rrb.Tabs(
                    rrb.TextLogView(origin="/log", name="frame log"),
                    time_series("/timing", "stage time (ms, wall)"),
                    time_series("/photometry", "photometric correction (px)"),
                    rrb.TextDocumentView(origin="/dataset", name="dataset"),
                ),
                column_shares=[2, 2, 2],
            ),
            rrb.Grid(*plots, grid_columns=4),
            row_shares=[1, 1],
        ),
        rrb.TimePanel(timeline="time", state="collapsed"),
        collapse_panels=True,
    )


def set_frame_time(rec: rr.RecordingStream, index: int, t_ns: int) -> None:
    """Both timelines: ``frame`` and the exposure ``time`` (only ``frame`` for a time outside int64 ns,
    which the reader reports as an unreadable frame)."""
    rec.set_time("frame", sequence=int(index))
    if 0 <= t_ns < 2**63:
        rec.set_time("time", timestamp=np.datetime64(int(t_ns), "ns"))


def ideal_to_image_px(camera: Camera, uv_ideal: F64) -> F64:
    """Map ideal pinhole pixels (N, 2) to raw image pixels through the camera's distortion."""
    uv = np.asarray(uv_ideal, dtype=np.float64)
    if not camera.has_distortion:
        return uv
    xn = np.stack([(uv[:, 0] - camera.cx) / camera.fx, (uv[:, 1] - camera.cy) / camera.fy], axis=-1)
    xd = camera.distort(xn)
    return np.stack([camera.fx * xd[:, 0] + camera.cx, camera.fy * xd[:, 1] + camera.cy], axis=-1)


def _ellipse_strip(camera: Camera, ellipse, n: int = 256) -> F64:
    """Closed polyline (n+1, 2) in image pixels of an ``opnav.geometry.Ellipse`` in ideal pixels."""
    pts = ellipse.points(n)
    return ideal_to_image_px(camera, np.vstack([pts, pts[:1]]))


def _conic_strip(camera: Camera, conic: F64, n: int = 256) -> F64 | None:
    """Closed polyline (n+1, 2) of an ellipse conic in image pixels, or None if it is not an ellipse."""
    try:
        ellipse = conic_to_ellipse(conic)
    except ValueError:
        return None
    return _ellipse_strip(camera, ellipse, n)


def packed_rgba(rgb) -> NDArray[np.uint32]:
    """Colours (N, 3) or one (3,) uint8-range RGB as Rerun's packed 0xRRGGBBAA (N,) uint32, opaque.

    Rerun packs u8 triples in Python on every log call (~70 µs per archetype, measured); packed
    values pass straight through.
    """
    c = np.atleast_2d(np.asarray(rgb)).astype(np.uint32)
    return (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | np.uint32(0xFF)


PACKED = {name: packed_rgba(rgb) for name, rgb in COLORS.items()}
""":data:`COLORS` packed once (``colors=PACKED["edges"]``)."""


def residual_colors(residual_px: F64, *, scale_px: float = 0.5) -> NDArray[np.uint32]:
    """Diverging colours for signed residuals: blue (inside) – white (0) – red (outside), saturating at ±scale;
    packed RGBA (:func:`packed_rgba`)."""
    s = np.clip(np.asarray(residual_px, dtype=np.float64) / scale_px, -1.0, 1.0)[:, None]
    white = np.array([255.0, 255.0, 255.0])
    red, blue = np.array([230.0, 30.0, 30.0]), np.array([30.0, 90.0, 230.0])
    rgb = np.where(s >= 0, white + s * (red - white), white - s * (blue - white))
    return packed_rgba(rgb.astype(np.uint8))


def log_static(rec: rr.RecordingStream, info: DatasetInfo, body: Body, camera: Camera, *, source: str, options: dict) -> None:
    """Static entities: body ellipsoid, camera intrinsics (Pinhole), dataset metadata and series styles."""
    rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(
        "/world/body",
        rr.Ellipsoids3D(half_sizes=[np.asarray(body.radii_m) * KM], colors=[(200, 110, 70)], fill_mode="solid", labels=[body.name]),
        static=True,
    )
    rec.log(
        IMAGE,
        rr.Pinhole(
            image_from_camera=camera.K,
            resolution=[camera.width, camera.height],
            camera_xyz=rr.ViewCoordinates.RDF,
            image_plane_distance=5.0 * body.radii_m[0] * KM,  # a frustum visible next to the body
        ),
        static=True,
    )
    lines = [f"# {info.scenario or 'dataset'}", "", f"- source: `{source}`", f"- errors are against: {truth_provenance(info).label}",
             f"- body: {info.body}, radii {info.radii_m} m, GM {info.gm} m³/s²"]
    lines += [f"- generator: {info.generator}, seed {info.seed}, epoch {info.epoch_utc}"]
    lines += [f"- camera: {camera.to_dict()}"]
    lines += [f"- {k}: {v}" for k, v in {**info.extra, **options}.items()]
    rec.log("/dataset", rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN), static=True)
    for path, (names, colors) in series_styles(options.get("measurement")).items():
        # a line through the frames and a dot on each one: with a cadence of minutes the dots show where frames are
        rec.log(path, rr.SeriesLines(names=names, colors=colors),
                rr.SeriesPoints(names=names, colors=colors, marker_sizes=[MARKER_SIZE] * len(names)), static=True)


MARKER_SIZE = 2.5
"""Radius of the dot on each frame of a time series, UI points."""
AXIS_COLORS = ((230, 80, 80), (60, 170, 90), (80, 120, 230))
"""along / cross1 / cross2 (and x, y, z): red, green, blue."""
STORED_COLORS = ((150, 60, 150), (200, 150, 30), (40, 170, 190))
"""The stored attitude's δθx, δθy, δθz: purple, ochre, teal — never the star solve's red, green, blue."""
BOUND_GREY = (120, 120, 120)
"""χ² bounds and ‖error‖: a mid grey, visible on the viewer's light and dark themes (white is not)."""


def series_styles(measurement: str | None = None) -> dict[str, tuple[list[str], list[tuple[int, int, int]]]]:
    """Entity → (series names, colours) of every float64 series; ``measurement`` (a ``--measurement``
    value) names the innovation components."""
    styles = {
        "/errors/center": (["centre Δu", "centre Δv"], [AXIS_COLORS[0], AXIS_COLORS[2]]),
        "/errors/center/crlb": (["centre CRLB σ"], [BOUND_GREY]),
        "/errors/los/los": (["LOS angle"], [AXIS_COLORS[1]]),
        "/errors/los/radius": (["apparent radius"], [(230, 160, 40)]),
        "/errors/position/norm": (["‖error‖"], [BOUND_GREY]),
        "/filter/nis": (["NIS", "NIS χ² 2.5 % (its dof)", "NIS χ² 97.5 % (its dof)"], [(150, 70, 230), (190, 160, 230), (190, 160, 230)]),
        "/filter/nees": (["NEES (position, 3 dof)", "NEES χ²₃ 2.5 %", "NEES χ²₃ 97.5 %"], [(230, 110, 0), (240, 190, 130), (240, 190, 130)]),
        "/filter/limb_nis": (["limb-point NIS of the measurement"], [(40, 170, 190)]),
        "/timing/stages": ([f"{s} (wall)" for s in TIMED_STAGES], [AXIS_COLORS[0], AXIS_COLORS[1], AXIS_COLORS[2], (230, 160, 40)]),
        "/timing/logging": (["logging (wall)"], [(150, 70, 230)]),
    }
    for axis, color in zip(POSITION_AXES, AXIS_COLORS):
        dim = tuple((c + 2 * 200) // 3 for c in color)
        styles[f"/errors/position/{axis}"] = ([f"{axis} error", f"{axis} +3σ", f"{axis} −3σ"], [color, dim, dim])
        styles[f"/errors/velocity/{axis}"] = ([f"{axis} velocity error", f"{axis} +3σ", f"{axis} −3σ"], [color, dim, dim])
        styles[f"/errors/horizon/{axis}"] = ([f"{axis} horizon position error", f"{axis} +3σ (reported)", f"{axis} −3σ (reported)"],
                                              [color, dim, dim])  # fmt: skip
    styles["/errors/attitude/stars"] = ([f"star solve δθ{a}" for a in "xyz"], list(AXIS_COLORS))
    styles["/errors/attitude/stored"] = ([f"stored δθ{a}" for a in "xyz"], list(STORED_COLORS))
    for k, (name, unit) in enumerate(innovation_components(measurement)):
        color = AXIS_COLORS[k]
        dim = tuple((c + 2 * 200) // 3 for c in color)
        styles[f"/filter/innovation/{k}"] = ([f"{name} ({unit})", f"{name} +3√S", f"{name} −3√S"], [color, dim, dim])
    return styles


def log_frame(rec: rr.RecordingStream, frame: Frame, *, with_image: bool) -> None:
    """Camera pose (true position, measured attitude → frustum), the raw 16-bit image, body rotation."""
    rec.log("/world/body", rr.Transform3D(quaternion=rr.Quaternion(xyzw=frame.q_inertial_from_body)))
    position = frame.truth.position_m if frame.truth is not None else None
    if position is not None:
        rec.log("/world/camera", rr.Transform3D(translation=np.asarray(position) * KM, quaternion=rr.Quaternion(xyzw=frame.q_inertial_from_cam)))
    if with_image:
        rec.log(IMAGE, rr.Image(frame.image))


def log_truth(rec: rr.RecordingStream, frame: Frame) -> None:
    """Exact limb conic, projected centre, star centroids (image) and the true position (3D)."""
    truth = frame.truth
    if truth is None:
        return
    strip = _conic_strip(frame.camera, truth.limb_conic)
    if strip is not None:
        rec.log(f"{IMAGE}/conic/true", rr.LineStrips2D([strip], colors=PACKED["true"], radii=[0.5]))
    center = ideal_to_image_px(frame.camera, np.asarray(truth.center_px, dtype=np.float64)[None])
    rec.log(f"{IMAGE}/center/true", rr.Points2D(center, colors=PACKED["true"], radii=[2.0]))
    if truth.stars is not None and len(truth.stars.uv_px):
        rec.log(f"{IMAGE}/stars/true", rr.Points2D(ideal_to_image_px(frame.camera, truth.stars.uv_px), colors=PACKED["stars"], radii=[3.0]))
    rec.log("/world/truth/position", rr.Points3D([np.asarray(truth.position_m) * KM], colors=PACKED["true"], radii=[-4.0]))


def log_extraction(rec: ColumnBatcher, frame: Frame, result: ExtractionResult) -> None:
    """Every extraction stage on the image: block, candidates, pseudo-edges, limb points by residual, outliers, fit.

    Limb points are coloured by their Sampson distance to the fit (``opnav.limb.ellipse_fit``, + outside); those whose
    operator window touches a saturated pixel are marked again (``limb/saturated``) and counted under
    ``/photometry/saturated_points``; entities of stages that did not run are cleared.
    """
    paths = ("segmentation", "edges", "pseudo_edges", "limb/points", "limb/outliers", "limb/saturated", "limb/offsets", "conic/fit")
    present: set[str] = set()
    seg = result.segmentation
    if seg is not None:
        u0, v0, u1, v1 = seg.bbox
        rec.log(f"{IMAGE}/segmentation", rr.Boxes2D(mins=[[u0 - 0.5, v0 - 0.5]], sizes=[[u1 - u0, v1 - v0]]))
        present.add("segmentation")
    edges = result.edges
    if edges is not None and len(edges.uv_px):
        kept = np.ones(len(edges.uv_px), dtype=bool)
        if result.pseudo_edges is not None:
            kept = result.pseudo_edges.kept
            removed = result.pseudo_edges.removed
            if removed.any():
                rec.log(f"{IMAGE}/pseudo_edges", rr.Points2D(edges.uv_px[removed], colors=PACKED["pseudo_edges"], radii=[0.6]))
                present.add("pseudo_edges")
        if kept.any():
            rec.log(f"{IMAGE}/edges", rr.Points2D(edges.uv_px[kept], colors=PACKED["edges"], radii=[0.4]))
            present.add("edges")
    limb, fit = result.limb_points, result.fit
    if limb is not None and len(limb.uv_px):
        inliers = np.ones(len(limb.uv_px), dtype=bool) if fit is None else fit.inliers
        pts = limb.uv_px[inliers]
        if fit is not None:
            colors = residual_colors(np.nan_to_num(sampson_distance(fit.conic, limb.uv_ideal_px[inliers])))
        else:
            colors = np.full(len(pts), 0xFFFFFFFF, dtype=np.uint32)
        rec.log(f"{IMAGE}/limb/points", rr.Points2D(pts, colors=colors, radii=[0.5]))
        present.add("limb/points")
        if (~inliers).any():
            rec.log(f"{IMAGE}/limb/outliers", rr.Points2D(limb.uv_px[~inliers], colors=PACKED["outliers"], radii=[1.0]))
            present.add("limb/outliers")
        if limb.saturated is not None and limb.saturated.any():
            rec.log(f"{IMAGE}/limb/saturated", rr.Points2D(limb.uv_px[limb.saturated], colors=PACKED["saturated"], radii=[0.8]))
            present.add("limb/saturated")
    if result.saturation is not None:  # every frame, so the series shows where saturation starts and ends
        rec.log_scalars("/photometry/saturated_points", np.float64(result.saturation.n_points))
    if fit is not None:  # the fit carries its ellipse (eq. 33–36): no conic_to_ellipse again
        rec.log(f"{IMAGE}/conic/fit", rr.LineStrips2D([_ellipse_strip(frame.camera, fit.ellipse)], colors=PACKED["fit"], radii=[0.4]))
        present.add("conic/fit")
    if result.limb_offsets is not None and limb is not None and len(limb.uv_px):
        log_limb_offsets(rec, result)
        present.add("limb/offsets")
    for p in paths:
        if p not in present:
            rec.log(f"{IMAGE}/{p}", rr.Clear(recursive=False))


OFFSET_ARROW_SCALE = 20.0
"""Photometric correction arrows are drawn this many times longer than the offset (0.1 px → 2 px)."""


def log_limb_offsets(rec: ColumnBatcher, result: ExtractionResult) -> None:
    """The photometric correction of each limb point: an arrow from the corrected point to where the operator
    put the edge (× ``OFFSET_ARROW_SCALE``), its predicted offset and its residual from the refitted limb
    (px, + outward) as per-point values; the law's free parameter, the PSF σ, the offset consider σs, the
    lit disk's albedo contrast and its pattern's correlation length, px (``opnav.measure.albedo_contrast``) as series
    under ``/photometry``; for a limb placed by the limb-profile fit (``opnav.limb.profile_fit``) its reduced χ², pixels
    used and rejected, iterations, the σ of its PSF σ and of its three modes (px), whether it kept the uniform-albedo
    model (1) or the full one (0), and the clipped sky floor (DN) it modelled, if any, under ``/photometry/profile_fit``."""
    limb, fit, prof = result.limb_points, result.fit, result.limb_offsets
    normal = prof.normals(limb)
    delta = prof.at(normal)
    residual = np.nan_to_num(sampson_distance(fit.conic, limb.uv_ideal_px)) if fit is not None else np.zeros(len(delta))
    rec.log(f"{IMAGE}/limb/offsets", rr.Arrows2D(origins=limb.uv_px, vectors=OFFSET_ARROW_SCALE * delta[:, None] * normal,
                                                 colors=residual_colors(residual), radii=[0.25]),
            rr.AnyValues(predicted_offset_px=delta, residual_px=residual))
    rec.log_scalars("/photometry/psf_sigma_px", np.float64(prof.psf_sigma_px))
    rec.log_scalars("/photometry/offset_sigma_px", np.asarray(prof.sigma_px, dtype=np.float64))
    rec.log_scalars("/photometry/mean_offset_px", np.float64(np.mean(delta)))
    for name in ("albedo_contrast", "albedo_correlation_px"):  # measured on lit disks only
        if np.isfinite(getattr(prof, name)):
            rec.log_scalars(f"/photometry/{name}", np.float64(getattr(prof, name)))
    if prof.fit is not None:  # the limb-profile fit's own diagnostics
        f = prof.fit
        for name, value in (("chi2_per_dof", f.chi2_per_dof), ("pixels", f.n_pixels), ("rejected_pixels", f.n_rejected),
                            ("iterations", f.iterations), ("psf_sigma_sd_px", f.psf_sigma_sd_px), ("band_contrast", f.band_contrast),
                            ("albedo_model", float(ALBEDO_MODELS.index(f.model)))):
            rec.log_scalars(f"/photometry/profile_fit/{name}", np.float64(value))
        rec.log_scalars("/photometry/profile_fit/mode_sigma_px", np.sqrt(np.diag(f.cov_px2)))
        if f.form_cov_px2 is not None:  # the law's other forms' change of the modes (Hapke's H)
            rec.log_scalars("/photometry/profile_fit/form_sigma_px", np.sqrt(np.diag(f.form_cov_px2)))
        if np.isfinite(f.sky_floor_dn):
            rec.log_scalars("/photometry/profile_fit/sky_floor_dn", np.float64(f.sky_floor_dn))
    law = prof.law
    if law is not None and law.free_parameter is not None and getattr(law, law.free_parameter) is not None:
        rec.log_scalars(f"/photometry/{law.name}/{law.free_parameter}", np.float64(getattr(law, law.free_parameter)))


def log_measurement(rec: ColumnBatcher, frame: Frame, measurement: Measurement | None) -> None:
    """Measured centre (image) and LOS ray (3D, from the true camera position to the measured range)."""
    if not measurement:
        rec.log(f"{IMAGE}/center/measured", rr.Clear(recursive=False))
        rec.log("/world/los", rr.Clear(recursive=False))
        return
    if np.isfinite(measurement.nis):
        rec.log_scalars("/filter/limb_nis", float(measurement.nis))  # limb-point residual statistic (≈ 1)
    center = ideal_to_image_px(frame.camera, np.asarray(measurement.center_px, dtype=np.float64)[None])
    rec.log(f"{IMAGE}/center/measured", rr.Points2D(center, colors=PACKED["measured"], radii=[2.0]))
    if frame.truth is None:
        return
    rng = measurement.range_m if np.isfinite(measurement.range_m) else float(np.linalg.norm(frame.truth.position_m))
    los_inertial = Rotation.from_quat(frame.q_inertial_from_cam).apply(np.asarray(measurement.los_cam, dtype=np.float64))
    rec.log(
        "/world/los",
        rr.Arrows3D(origins=[np.asarray(frame.truth.position_m) * KM], vectors=[los_inertial * rng * KM], colors=PACKED["measured"]),
    )


def log_filter(rec: rr.RecordingStream, step: FilterStep | None) -> None:
    """EKF posterior position (3D) and its 3σ covariance ellipsoid (nothing before the filter has a state)."""
    if step is None or not np.all(np.isfinite(step.x_post[:3])):
        return
    x = step.x_post
    P = np.asarray(step.P_post, dtype=np.float64)[:3, :3]
    lam, vec = np.linalg.eigh(0.5 * (P + P.T))
    if np.linalg.det(vec) < 0:
        vec[:, 2] = -vec[:, 2]
    q = Rotation.from_matrix(vec).as_quat()
    pos = np.asarray(x[:3]) * KM
    rec.log("/world/estimate/position", rr.Points3D([pos], colors=PACKED["estimate"], radii=[-4.0]))
    rec.log(
        "/world/estimate/covariance",
        rr.Ellipsoids3D(centers=[pos], half_sizes=[3.0 * np.sqrt(np.maximum(lam, 0.0)) * KM], quaternions=[rr.Quaternion(xyzw=q)], colors=PACKED["estimate"]),
    )


def log_star_attitude(rec: ColumnBatcher, frame: Frame, attitude: AttitudeUsed, row: FrameRow) -> None:
    """Detected stars on the image (matched / unmatched) and the attitude errors against truth (a fallback to the
    stored attitude is in the row's reason, so in the frame's log line).

    The errors are the row's (:func:`replay.harness.score_frame`): rotation vectors δθ of
    R_est = R_true exp([δθ]×), camera frame, rad (float64), the star solve's (when it succeeded) and
    the stored attitude's, on the same plot.
    """
    det, solve = attitude.detections, attitude.solve
    present: set[str] = set()
    if det is not None and len(det):
        matched = solve.matched if solve is not None else np.zeros(len(det), dtype=bool)
        for name, mask in (("matched", matched), ("unmatched", ~matched)):
            if mask.any():
                rec.log(f"{IMAGE}/stars/{name}", rr.Points2D(det.uv_px[mask], colors=PACKED[f"stars_{name}"], radii=[4.0]))
                present.add(name)
    for name in ("matched", "unmatched"):
        if name not in present:
            rec.log(f"{IMAGE}/stars/{name}", rr.Clear(recursive=False))
    for source, error in (("stored", row.attitude_error_stored_rad), ("stars", row.attitude_error_stars_rad)):
        if np.all(np.isfinite(error)):
            rec.log_scalars(f"/errors/attitude/{source}", error)


def log_row(rec: ColumnBatcher, row: FrameRow) -> None:
    """Float64 time series of every error with its ±3σ, NIS/NEES with their per-step χ² 95 % bounds, the
    innovations with ±3√S, stage times; one frame-log line per frame (:func:`frame_line`)."""

    def scalars(path: str, *values: float) -> None:
        if np.all(np.isfinite(values)):
            rec.log_scalars(path, values)

    scalars("/errors/center", *row.center_error_px)
    scalars("/errors/los/los", row.los_error_rad)
    scalars("/errors/los/radius", row.radius_error_rad)
    if row.nis_dof > 0:
        scalars("/filter/nis", row.nis, *chi2_bounds(row.nis_dof))
    scalars("/filter/nees", row.nees, *chi2_bounds(3))
    for i, axis in enumerate(POSITION_AXES):
        for path, e, s in (("position", row.position_error_rtn_m[i], row.position_sigma_rtn_m[i]),
                           ("velocity", row.velocity_error_rtn_mps[i], row.velocity_sigma_rtn_mps[i]),
                           ("horizon", row.meas_position_error_rtn_m[i], row.meas_position_sigma_rtn_m[i])):  # fmt: skip
            scalars(f"/errors/{path}/{axis}", e, 3.0 * s, -3.0 * s)
    for k in range(INNOVATION_SLOTS):
        scalars(f"/filter/innovation/{k}", row.innovation[k], 3.0 * row.innovation_sigma[k], -3.0 * row.innovation_sigma[k])
    scalars("/errors/position/norm", float(np.linalg.norm(row.position_error_m)))
    if all(k in row.timings_ms for k in TIMED_STAGES):
        scalars("/timing/stages", *(row.timings_ms[k] for k in TIMED_STAGES))
    level = {"measured": rr.TextLogLevel.INFO, "unreadable": rr.TextLogLevel.ERROR}.get(row.status, rr.TextLogLevel.WARN)
    rec.log("/log", rr.TextLog(frame_line(row), level=level))


@lru_cache(maxsize=64)
def chi2_bounds(dof: int) -> tuple[float, float]:
    """Two-sided 95 % interval of one χ²(dof) value (``opnav.stats.mean_chi2_band(dof, 1)``); cached: SciPy's
    quantile costs 1–9 ms a call here and every frame's log asks for it three times."""
    return mean_chi2_band(int(dof), 1).bounds


def frame_line(row: FrameRow) -> str:
    """The frame log's line: status, then the centre, position and velocity errors and NIS where they exist,
    then the reason of a frame that was not measured."""
    parts = [f"frame {row.index}: {row.status}"]
    if np.all(np.isfinite(row.center_error_px)):
        parts.append(f"centre err {np.linalg.norm(row.center_error_px):.3g} px")
    if np.all(np.isfinite(row.position_error_m)):
        parts.append(f"position err {np.linalg.norm(row.position_error_m):.3g} m")
    if np.all(np.isfinite(row.velocity_error_rtn_mps)):
        parts.append(f"velocity err {np.linalg.norm(row.velocity_error_rtn_mps):.3g} m/s")
    if np.isfinite(row.nis) and row.nis_dof > 0:
        lo, hi = chi2_bounds(row.nis_dof)
        parts.append(f"NIS {row.nis:.3g} ({row.nis_dof} dof, 95 % {lo:.2g}–{hi:.2g})")
    if np.isfinite(row.nees):
        parts.append(f"NEES {row.nees:.3g}")
    line = ", ".join(parts)
    return f"{line} — {row.reason}" if row.reason else line


def log_crlb(rec: ColumnBatcher, row: FrameRow) -> None:
    """The truth's Cramér–Rao bound of the centre, σ_CRLB = √tr Σ px, beside the centre error (when the truth has one)."""
    if np.isfinite(row.center_crlb_px):
        rec.log_scalars("/errors/center/crlb", np.float64(row.center_crlb_px))


def log_damage(rec: rr.RecordingStream, reason: str) -> None:
    """A log line for damage to the file that is not tied to one frame (e.g. a truncated tail)."""
    rec.log("/log", rr.TextLog(f"file damage: {reason}", level=rr.TextLogLevel.ERROR))


def log_trajectories(rec: rr.RecordingStream, truth_positions_m: F64, estimate_positions_m: F64) -> None:
    """Whole true and estimated trajectories as static line strips (km)."""
    if len(truth_positions_m) > 1:
        rec.log("/world/trajectory/true", rr.LineStrips3D([truth_positions_m * KM], colors=PACKED["true"]), static=True)
    if len(estimate_positions_m) > 1:
        rec.log("/world/trajectory/estimate", rr.LineStrips3D([estimate_positions_m * KM], colors=PACKED["estimate"]), static=True)


class RecordLogger:
    """Callable for :func:`replay.harness.run_replay`'s ``on_record``: logs one record, returns ms spent.

    The per-frame entities go through a :class:`replay.rerun_columns.ColumnBatcher` (``out``): one
    chunk per entity every ``frames_per_chunk`` frames (1 for a live viewer), raw images at once.
    The time returned includes the flush on the frames that flush (the mean over frames is the
    cost per frame).  Keeps only the true and estimated positions (3 floats each per frame, in
    ``array('d')``) for the final trajectories.
    ``image_every``: log the raw image on every N-th logged frame (1 = all; overlays are always logged).
    ``body_radius_m``: with it, :meth:`finish` sends the default blueprint again with the 3D eye framed on
    the body and the whole trajectory (:func:`eye_on`), which is known only then; ``against`` names what the
    errors are against in that blueprint (:func:`blueprint`).
    """

    def __init__(self, rec: rr.RecordingStream, *, image_every: int = 1, frames_per_chunk: int = DEFAULT_FRAMES,
                 body_radius_m: float | None = None, against: str = "simulator truth") -> None:  # fmt: skip
        if image_every < 1:
            raise ValueError(f"--image-every must be a positive integer, got {image_every}")
        self.rec = rec
        self.out = ColumnBatcher(rec, frames=frames_per_chunk)
        self.image_every = image_every
        self.body_radius_m = body_radius_m
        self.against = against
        self._n = 0
        self._truth = array("d")
        self._estimate = array("d")

    def __call__(self, record: FrameRecord) -> float:
        t0 = time.perf_counter()
        rec, row, frame = self.out, record.row, record.frame
        set_frame_time(rec, row.index, row.t_ns)
        if frame is not None:
            log_frame(rec, frame, with_image=self._n % self.image_every == 0)
            log_truth(rec, frame)
            if record.extraction is not None:
                log_extraction(rec, frame, record.extraction)
            if record.attitude is not None:
                log_star_attitude(rec, frame, record.attitude, row)
            log_measurement(rec, frame, record.measurement)
            log_filter(rec, record.step)
            if frame.truth is not None:
                self._truth.extend(np.asarray(frame.truth.position_m, dtype=np.float64))
            step = record.step
            if step is not None and np.all(np.isfinite(step.x_post[:3])):
                self._estimate.extend(np.asarray(step.x_post[:3], dtype=np.float64))
            self._n += 1
        log_row(rec, row)
        log_crlb(rec, row)
        rec.end_frame()
        elapsed_ms = 1e3 * (time.perf_counter() - t0)
        rec.log_scalars("/timing/logging", elapsed_ms)
        return elapsed_ms

    def damage(self, reason: str) -> None:
        """:func:`log_damage` at the current frame (``run_replay``'s ``on_damage``)."""
        log_damage(self.out, reason)

    def finish(self) -> None:
        """Send the buffered rows, log the trajectories, the blueprint framed on them, and flush the stream."""
        self.out.flush()
        truth = np.frombuffer(self._truth).reshape(-1, 3)
        log_trajectories(self.rec, truth, np.frombuffer(self._estimate).reshape(-1, 3))
        if self.body_radius_m is not None:
            self.rec.send_blueprint(blueprint(eye_on(self.body_radius_m, truth), against=self.against), make_active=True,
                                    make_default=True)
        self.rec.flush()
