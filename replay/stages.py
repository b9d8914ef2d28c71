"""Wire the opnav stages into the replay harness: extraction → measurement → EKF, one frame at a time.

Per frame, with the frame's *stored* (measured) attitude:

1. ``opnav.limb.extract`` on the raw image with the Sun direction and the body orientation in
   the camera frame (``Frame.sun_dir_cam``, ``Frame.R_cam_from_body``) and the catalogue body;
2. ``opnav.measure.measurement.measure_extraction`` — the function ``opnav measure`` calls — on the
   extraction, with what the dataset knows: the body's radii, the image, the Sun direction and the
   sensor gain and bias (:func:`sensor_model`; without a stated gain it is estimated from the image
   by photon transfer, as ``opnav measure`` does), and the method's :func:`noise_model`.  All
   sub-pixel limb points go to the horizon solve (it does its own covariance-aware outlier
   rejection), with per-point covariances from the edge-noise model (image noise the segmentation
   measured plus shot noise of the limb and the sky above the bias) and the systematic limb-offset
   consider terms;
3. ``filter.ekf.NavFilter.process_frame`` with the chosen measurement model and the dataset's
   attitude-knowledge error (:func:`attitude_sigma`) added to each measurement's covariance.

With ``--attitude stars`` the attitude comes from the stars in the same image (:func:`solve_attitude`,
the pipeline's attitude stage, run with the extraction wherever it runs): stars are detected off the
body (``opnav.limb.zhang.pipeline.detect_stars``, the segmented disk grown by :data:`EXCLUDE_GROW_PX` excluded),
identified against the dataset's catalogue (``opnav.stars.catalog``) with the stored attitude and
its σ as the prior, and solved by weighted Wahba (``opnav.stars.attitude``).  The measurement is then
made with the estimated attitude (``R_cam_from_body``) and the filter gets the estimated attitude
and its covariance (``opnav.stars.attitude.with_attitude_covariance``) instead of the stored one and
the dataset's σ.  A frame whose solve fails uses the stored attitude and σ; the reason is logged
and counted (``metrics.json`` → ``filter.attitude``).  Extraction itself runs with the stored
attitude (its segmentation gives the body mask the star detection needs; the attitude only steers
its Sun-side pseudo-edge test and body-shape options, insensitive to 1e-4 rad).
"""

from __future__ import annotations

import time
import tomllib
from collections import Counter
from collections.abc import Iterable
from dataclasses import replace

import cv2
import numpy as np
from numpy.typing import NDArray

from opnav.bodies import BODIES, Body, body_from_radii
from opnav.failure import Failure, FailureCode
from opnav.frame import DatasetInfo, Frame
from opnav.limb import ExtractionConfig, ExtractionResult, METHODS
from opnav.limb.offset_model import MODEL_METHODS
from opnav.measure.limb_noise import DU_ZERNIKE5, DU_ZERNIKE5_WIDE, EdgeNoiseModel, estimate_noise_dn
from opnav.mcap_format.body_photometry import law_from_metadata
from opnav.mcap_format.reader import saturation_dn
from opnav.measure.measurement import Measurement, measure_extraction
from opnav.measure.pipeline import Photometry, corrected_noise_model, frame_psf, photometric_extract
from opnav.measure.psf_calibration import CALIBRATION_FRAMES, CALIBRATION_SCAN, PsfCalibration, combine_psf
from opnav.photometry import ReflectanceLaw
from opnav.measure.noise_models import default_noise_model
from opnav.stars.attitude import star_attitude, with_attitude_covariance
from opnav.stars.catalog import StarCatalog, dataset_catalog
from opnav.stars.detect import detect_stars
from opnav.stats import chi2_quantile

from filter.ekf import FilterStep, NavConfig, NavFilter
from filter.nees_band import NeesBandRecorder
from filter.models import ModelKind, attitude_sigmas

from replay.harness import INNOVATION_COMPONENTS, INNOVATION_SLOTS, AttitudeUsed, Pipeline, stored_attitude

NOISE_MODEL: EdgeNoiseModel = DU_ZERNIKE5_WIDE
"""Limb-point noise model of replay's ``du`` measurements (also ``du-poly``, ``du-gauss`` and ``canny``,
which have no calibration of their own): the ``du`` model with the texture floor and the systematic
limb-offset consider terms calibrated on rendered wide-field frames of 20–300 px apparent radius."""


def noise_model(method: str) -> EdgeNoiseModel:
    """Limb-point noise model of ``method``'s measurements in replay.

    The per-point operator terms of eq. (N1) — window and efficiency κ — are the method's own
    (:func:`opnav.measure.measurement.default_noise_model`: ``mortari`` and ``zhang``); the scene terms — the
    texture floor σ_min and the limb-offset consider σ₀, σ₁ — come from the wide-field calibration
    (:data:`NOISE_MODEL`): the methods' own σ₀, σ₁ (0.05–0.10 px) were calibrated on smooth bodies, like
    ``DU_ZERNIKE5``'s (0.11 / 0.08 px), which the textured wide-field frames of replay's datasets raise to
    0.36 px for ``du``, and those offsets come from the scene's photometry and texture at the limb, not
    from the edge operator.
    Methods without a model of their own use :data:`NOISE_MODEL` unchanged
    (``docs/results/replay.md`` compares the choices on ``datasets/default.toml``).
    """
    own = default_noise_model(method)
    if own is DU_ZERNIKE5:  # du and the methods that borrow its model
        return NOISE_MODEL
    return replace(NOISE_MODEL, window_px=own.window_px, efficiency=own.efficiency)

ATTITUDES = ("stored", "stars")
LIMB_BIAS_TAU_S = 7000.0
"""Default ``--bias-tau``: the limb-offset bias states' Gauss–Markov correlation time, s (``filter.ekf``)."""
LIMB_BIAS_CONSTANT_FRACTION = 0.0
"""Default ``--bias-constant-fraction``: the part of each frame's offset variance that is constant over the pass."""
ONE_RUN_BAND_DRAWS = 2000
"""Error trajectories drawn for the report's one-run NEES band (``filter.nees_band``): its 2.5 / 97.5 % quantiles to
≈ ±3 % of the band, at ≈ 0.6 ms of the main process's CPU a frame (4,000: twice that)."""

MODEL_KINDS = {"los-diameter": ModelKind.LOS_DIAMETER, "pixel": ModelKind.PIXEL_RADIUS, "horizon": ModelKind.POSITION}


def dataset_body(info: DatasetInfo) -> Body:
    """The catalogue body named by the dataset (its stored radii and GM win), or a custom body."""
    known = BODIES.get(info.body.lower())
    if known is None:
        return body_from_radii(info.radii_m, name=info.body or "custom", gm=info.gm)
    return Body(known.name, tuple(info.radii_m), info.gm or known.gm, known.j2, known.reference_radius_m, known.naif_id,
                known.self_luminous)


def sensor_model(info: DatasetInfo) -> tuple[float | None, float]:
    """Gain (e⁻/DN) and bias (DN) of the camera, for the shot-noise term of the limb-point covariance.

    From the dataset metadata: ``extra`` keys ``gain_e_per_dn``/``bias_dn``, else the ``[sensor]``
    table of the scenario TOML the simulator embeds (``extra["scenario_toml"]``).  (None, 0) when
    unknown: the measurement then estimates the gain from the image by photon transfer
    (``measure_extraction``), and takes the whole background level as sky.
    """
    extra = info.extra
    if "gain_e_per_dn" in extra:
        return (_metadata_number(extra["gain_e_per_dn"], "opnav.extra gain_e_per_dn", positive=True),
                _metadata_number(extra.get("bias_dn", 0.0), "opnav.extra bias_dn"))
    try:
        sensor = tomllib.loads(extra.get("scenario_toml", "")).get("sensor", {})
    except tomllib.TOMLDecodeError:
        return None, 0.0
    if not isinstance(sensor, dict):
        raise ValueError(f"dataset metadata: [sensor] of the embedded scenario TOML must be a table, got {sensor!r}")
    gain = sensor.get("gain_e_per_dn")
    return (None if gain is None else _metadata_number(gain, "scenario TOML sensor.gain_e_per_dn", positive=True),
            _metadata_number(sensor.get("bias_dn", 0.0), "scenario TOML sensor.bias_dn"))


def _metadata_number(value, key: str, *, positive: bool = False) -> float:
    """``value`` as a finite float (> 0 with ``positive``), or ValueError naming the metadata ``key``."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"dataset metadata: {key} = {value!r} is not a number") from None
    if not np.isfinite(x) or (positive and x <= 0):
        raise ValueError(f"dataset metadata: {key} = {value!r} must be a finite{' positive' if positive else ''} number")
    return x


def attitude_sigma(info: DatasetInfo) -> tuple[float, float, float]:
    """One-sigma knowledge error of the stored attitude about camera x, y, z, rad.

    From ``extra["attitude_sigma_rad"]`` (one number, the same on every axis, or three,
    comma-separated), else the ``[attitude] error_sigma_rad`` of the embedded scenario TOML (one or
    three); zeros (attitude taken as exact) when the dataset does not say.  The EKF adds it to each
    measurement's covariance.
    """
    if "attitude_sigma_rad" in info.extra:
        key = "opnav.extra attitude_sigma_rad"
        values = [_metadata_number(v, key) for v in info.extra["attitude_sigma_rad"].split(",")]
    else:
        key = "scenario TOML attitude.error_sigma_rad"
        try:
            table = tomllib.loads(info.extra.get("scenario_toml", "")).get("attitude", {})
        except tomllib.TOMLDecodeError:
            return (0.0, 0.0, 0.0)
        if not isinstance(table, dict):
            raise ValueError(f"dataset metadata: [attitude] of the embedded scenario TOML must be a table, got {table!r}")
        raw = table.get("error_sigma_rad", 0.0)
        values = [_metadata_number(v, key) for v in raw] if isinstance(raw, list) else [_metadata_number(raw, key)]
    if len(values) not in (1, 3) or not all(0 <= v <= 0.1 for v in values):
        raise ValueError(f"dataset metadata: {key} must be one number or three in [0, 0.1] rad, got {values!r}")
    x, y, z = values * 3 if len(values) == 1 else values
    return (x, y, z)


EXCLUDE_GROW_PX = 6
"""The segmented body (its convex hull) grown by this many px is excluded from star detection: the
detector's 9-px window must not straddle the limb."""

F64 = NDArray[np.float64]


def stored_attitude_cov(info: DatasetInfo) -> F64:
    """diag(σ²) (3, 3), rad², of the dataset's stored-attitude σ (:func:`attitude_sigma`)."""
    return np.diag(attitude_sigmas(attitude_sigma(info)) ** 2)


def exclusion_mask(extraction: ExtractionResult, shape: tuple[int, int]) -> NDArray[np.bool_] | None:
    """The segmented body's hull grown by :data:`EXCLUDE_GROW_PX`, or None without a segmentation."""
    seg = extraction.segmentation
    if seg is None or seg.hull.shape != shape:
        return None
    g = EXCLUDE_GROW_PX
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * g + 1, 2 * g + 1))
    u0, v0, u1, v1 = seg.bbox  # the hull lies inside the block: dilate the block grown by g only
    u0, v0, u1, v1 = max(u0 - g, 0), max(v0 - g, 0), min(u1 + g, shape[1]), min(v1 + g, shape[0])
    mask = np.zeros(shape, dtype=bool)
    mask[v0:v1, u0:u1] = cv2.dilate(seg.hull[v0:v1, u0:u1].astype(np.uint8), kernel).astype(bool)
    return mask


def solve_attitude(
    frame: Frame, extraction: ExtractionResult, catalog: StarCatalog, prior_cov_rad2: F64, *, gain_e_per_dn: float | None
) -> AttitudeUsed:
    """Detect, identify and solve the frame's attitude from its stars; the stored attitude when that fails.

    ``prior_cov_rad2`` (3, 3), rad²: covariance of the stored attitude (identification prior and
    the fallback's covariance).  Noise for the detector: the extraction's background σ, else
    ``estimate_noise_dn`` of the image.
    """
    stored = AttitudeUsed("stored", np.asarray(frame.q_inertial_from_cam, dtype=np.float64), prior_cov_rad2, None, None, None)
    t0 = time.perf_counter()
    noise_dn = extraction.noise_dn if np.isfinite(extraction.noise_dn) else estimate_noise_dn(frame.image)
    if not noise_dn > 0:
        return replace(stored, fallback=Failure(FailureCode.NO_NOISE_ESTIMATE, f"image background noise {noise_dn!r} DN"))
    sat = extraction.saturation  # the limb's saturation level (given or detected) flags saturated stars too
    detections = detect_stars(frame.image, noise_dn=float(noise_dn), exclude_mask=exclusion_mask(extraction, frame.image.shape),
                              gain_e_per_dn=gain_e_per_dn,
                              saturation_dn=None if sat is None or sat.level_dn is None else sat.threshold_dn)  # fmt: skip
    t1 = time.perf_counter()
    solve = star_attitude(frame.camera, catalog, detections.uv_px, detections.cov_px2, frame.q_inertial_from_cam, prior_cov_rad2)
    timings = {"detect": 1e3 * (t1 - t0), "solve": 1e3 * (time.perf_counter() - t1)}
    if not solve:
        fallback = Failure(FailureCode(solve.status), solve.reason)
        return replace(stored, fallback=fallback, solve=solve, detections=detections, timings_ms=timings)
    return AttitudeUsed("stars", solve.q_inertial_from_cam, solve.cov_rad2, None, solve, detections, timings)


def attitude_frame(frame: Frame, attitude: AttitudeUsed | None) -> Frame:
    """The frame with its stored attitude replaced by ``attitude`` (unchanged for None)."""
    return frame if attitude is None else replace(frame, q_inertial_from_cam=attitude.q_inertial_from_cam)


def innovation_components(measurement: str | None) -> tuple[tuple[str, str], ...]:
    """(name, unit) of each innovation component for a ``--measurement`` value (generic names when unknown)."""
    kind = MODEL_KINDS.get(measurement or "")
    if kind is None:
        return tuple((f"component {k}", "model units") for k in range(INNOVATION_SLOTS))
    return INNOVATION_COMPONENTS[kind.value]


MEASUREMENT_DOF = 3
"""Components of every measurement model's innovation (``filter.models``)."""


def state_labels(n: int) -> list[str]:
    """Name and unit of each element of an n-state filter vector (``filter.ekf.FilterStep``): position and
    velocity (inertial, body-relative), then the limb-offset bias states in units of each frame's offset covariance
    (``filter.ekf``): their Gauss–Markov part g (9 states), or a random-constant part c and g (12 states)."""
    labels = [f"r_{a} (m)" for a in "xyz"] + [f"v_{a} (m/s)" for a in "xyz"]
    if n == 9:
        labels += [f"limb bias Gauss–Markov g_{k} (σ)" for k in range(3)]
    elif n == 12:
        labels += [f"limb bias constant c_{k} (σ)" for k in range(3)] + [f"limb bias Gauss–Markov g_{k} (σ)" for k in range(3)]
    if len(labels) != n:
        raise ValueError(f"no state labels for a {n}-state filter")
    return labels


def tuning_dict(config: NavConfig, first: FilterStep | None) -> dict:
    """The filter's tuning for the report: process noise, gate, attitude σ, bias states, initialisation and the
    initial one-sigmas √diag P₀ of the first initialised step (None before one), in the order of
    :func:`state_labels`."""
    gate = float(chi2_quantile(config.gate_probability, MEASUREMENT_DOF)) if config.gate_probability < 1 else None
    p0 = None if first is None else np.sqrt(np.diag(np.asarray(first.P_post, dtype=np.float64))).tolist()
    return {
        "model": config.model.value,
        "Q": {"kind": "SNC white acceleration", "accel_psd_m2_s3": config.accel_psd_m2_s3},
        "gating": {"probability": config.gate_probability, "nis_threshold": gate, "dof": MEASUREMENT_DOF,
                   "max_consecutive_rejections_before_reset": config.max_consecutive_rejections},
        "attitude_sigma_rad": config.attitude_sigma_rad,
        "limb_bias_states": {"enabled": config.limb_bias_states, "tau_s": config.limb_bias_tau_s,
                             "constant_fraction": config.limb_bias_constant_fraction},
        "init": {"mode": config.init.mode.value, "velocity_sigma_mps": config.init.velocity_sigma_mps},
        "P0_sigma": p0,
        "P0_index": None if first is None else int(first.index),
    }  # fmt: skip


def summary_dict(summary) -> dict:
    """JSON-ready view of ``filter.ekf.FilterSummary`` (``final_x``/``final_sigma``: labelled by ``state_labels``)."""
    x = np.asarray(summary.final_x, dtype=np.float64)
    return {
        "n_steps": summary.n_steps,
        "counts": dict(summary.counts),
        "reasons": dict(summary.reasons),
        "n_updates": summary.n_updates,
        "n_rejected": summary.n_rejected,
        "mean_nis": summary.mean_nis,
        "nis_dof": summary.nis_dof,
        "mean_nis_bounds": list(summary.mean_nis_bounds),
        "final_t_ns": summary.final_t_ns,
        "final_x": x.tolist(),
        "final_sigma": np.sqrt(np.diag(np.asarray(summary.final_P, dtype=np.float64))).tolist(),
        "state_labels": state_labels(x.size),
    }


def replay_photometry(info: DatasetInfo, options) -> Photometry:
    """The photometric correction of a replay: off with ``--no-photometric``; the law ``--reflectance``
    names, else the one the dataset states (``photometry.*`` metadata, ``datasets/README.md``), else
    estimated from each image; the limb placed by the limb-profile fit with ``options.profile_fit``.  ValueError
    (naming the key) for a malformed stated law."""
    if not options.photometric:
        return Photometry(enabled=False)
    if options.reflectance == "estimate":
        return Photometry(profile_fit=options.profile_fit)
    if options.reflectance != "dataset":
        return Photometry(law=ReflectanceLaw(options.reflectance), profile_fit=options.profile_fit)
    return Photometry(law=law_from_metadata(info.extra, source="dataset metadata"), profile_fit=options.profile_fit)


FITTED_PSF_SOURCE = "fitted with each frame's limb"
"""``filter.psf.source`` (and the replay options' ``psf``) when the limb-profile fit solves the PSF with each limb."""


def calibrate_psf(frames: Iterable[Frame], info: DatasetInfo, options) -> PsfCalibration | None:
    """The PSF σ replay corrects every frame with (``opnav.measure.psf_calibration``): the per-frame solves of
    the first :data:`CALIBRATION_FRAMES` frames of ``frames`` (the dataset from its start) whose limb the
    correction covered, among the first :data:`CALIBRATION_SCAN`, combined.  None when the correction is off
    or has no model for the method or body, or no frame gave a solve (each frame then solves its own), and with the
    limb-profile fit (``Photometry.profile_fit``), which solves the PSF with each frame's limb.
    ``opnav measure DATASET --frame N``, study and Monte Carlo call it the same way, so they give replay's numbers."""
    photometry = replay_photometry(info, options)
    if not photometry.enabled or photometry.profile_fit or options.method not in MODEL_METHODS:
        return None
    body = dataset_body(info)
    if body.self_luminous:
        return None
    config = ExtractionConfig(method=options.method, saturation_dn=saturation_dn(info))
    index, sigma, points = [], [], []
    for n, frame in enumerate(frames):
        if n >= CALIBRATION_SCAN or len(index) >= CALIBRATION_FRAMES:
            break
        solved = frame_psf(frame.image, frame.camera, config, body=body, R_cam_from_body=frame.R_cam_from_body,
                           sun_dir_cam=frame.sun_dir_cam, photometry=photometry)
        if solved is not None and np.isfinite(solved[0]) and solved[0] > 0:  # a zero edge width says nothing of the PSF
            index.append(frame.index)
            sigma.append(solved[0])
            points.append(solved[1])
    return combine_psf(index, sigma, points) if index else None


def nav_config(info: DatasetInfo, options) -> NavConfig:
    """The replay's filter configuration for ``options`` (a ``replay.replay_cmd.ReplayOptions``): the measurement model,
    the dataset's attitude σ (0 with ``--attitude stars``: each measurement then carries its own attitude covariance,
    ``with_attitude_covariance``) and the limb-offset bias states with ``--bias-tau``, ``--bias-constant-fraction``."""
    return NavConfig(model=MODEL_KINDS[options.measurement],
                     attitude_sigma_rad=0.0 if options.attitude == "stars" else attitude_sigma(info),
                     limb_bias_states=True, limb_bias_tau_s=options.bias_tau_s,
                     limb_bias_constant_fraction=options.bias_constant_fraction)


def build_pipeline(info: DatasetInfo, options, psf: PsfCalibration | None = None) -> tuple[Pipeline, Body]:
    """The stage callables for ``options`` (a ``replay.replay_cmd.ReplayOptions``) and the dataset's body;
    ``psf`` (:func:`calibrate_psf`): the sequence's PSF for the photometric correction (None: solved per frame).

    With ``options.attitude == "stars"`` the pipeline's attitude stage is :func:`solve_attitude`
    (its :class:`~replay.harness.AttitudeUsed` goes to the measurement and the filter step), and the
    filter summary has an ``attitude`` entry counting the frames with a measurement by attitude
    source and the fallback codes.

    Raises
    ------
    ValueError
        Unknown ``--method``, ``--measurement`` or ``--attitude``, ``--bias-tau`` or ``--bias-constant-fraction`` out of
        range, or ``--attitude stars`` on a dataset without a star catalogue.
    """
    if options.method not in METHODS:
        raise ValueError(f"--method {options.method!r} is not available; choose one of {', '.join(METHODS)}")
    if options.measurement not in MODEL_KINDS:
        raise ValueError(f"--measurement {options.measurement!r} is unknown; choose one of {', '.join(MODEL_KINDS)}")
    if options.attitude not in ATTITUDES:
        raise ValueError(f"--attitude {options.attitude!r} is unknown; choose one of {', '.join(ATTITUDES)}")
    if not options.bias_tau_s > 0:
        raise ValueError(f"--bias-tau must be > 0 s (inf: a random constant), got {options.bias_tau_s!r}")
    if not 0.0 <= options.bias_constant_fraction < 1.0:
        raise ValueError(f"--bias-constant-fraction must be in [0, 1), got {options.bias_constant_fraction!r}")
    stars = options.attitude == "stars"
    catalog = dataset_catalog(info) if stars else None
    body = dataset_body(info)
    gain, bias = sensor_model(info)
    config = ExtractionConfig(method=options.method, saturation_dn=saturation_dn(info))
    limb_noise = noise_model(options.method)
    photometry = replay_photometry(info, options)
    if psf is not None and photometry.enabled:
        photometry = replace(photometry, solved_psf_px=psf.sigma_px)
    # replay does not smooth, and the summary comes from running sums: keep no step history (flat memory)
    nav = NavFilter(nav_config(info, options), body, keep_steps=False)

    prior_cov = stored_attitude_cov(info)
    attitude_counts: Counter[str] = Counter()
    fallback_reasons: Counter[str] = Counter()

    def run_extract(frame: Frame) -> ExtractionResult:
        return photometric_extract(frame.image, frame.camera, config, body=body, R_cam_from_body=frame.R_cam_from_body,
                                   sun_dir_cam=frame.sun_dir_cam, photometry=photometry).extraction

    def run_attitude(frame: Frame, extraction: ExtractionResult) -> AttitudeUsed:
        return solve_attitude(frame, extraction, catalog, prior_cov, gain_e_per_dn=gain)

    def run_measure(frame: Frame, extraction: ExtractionResult, attitude: AttitudeUsed | None = None) -> Measurement:
        frame = attitude_frame(frame, attitude)  # the measurement is expressed in the attitude used
        noise = limb_noise if extraction.limb_offsets is None else corrected_noise_model(extraction)
        return measure_extraction(
            frame.t_ns, frame.camera, extraction, image=frame.image, radii_m=body.radii_m, R_cam_from_body=frame.R_cam_from_body,
            noise_model=noise, gain_e_per_dn=gain, bias_dn=bias, sun_dir_cam=frame.sun_dir_cam,
        )  # fmt: skip

    first_init: list[FilterStep] = []
    # the one-run NEES band of correlated errors (filter.nees_band, eq. B1); 2,000 draws: ≈ 0.6 ms a frame
    one_run_band = NeesBandRecorder(draws=ONE_RUN_BAND_DRAWS)

    def run_step(frame: Frame, measurement: Measurement | None, attitude: AttitudeUsed | None = None) -> FilterStep:
        if attitude is None or measurement is None:  # stored attitude, or a predict-only step
            step = nav.process_frame(frame, measurement)
        else:
            attitude_counts[attitude.source] += 1
            if attitude.fallback is not None:
                fallback_reasons[str(attitude.fallback.code)] += 1
            step = nav.process_frame(attitude_frame(frame, attitude), with_attitude_covariance(measurement, attitude.cov_rad2, frame.camera))
        if not first_init and step.status == "initialised":
            first_init.append(step)
        one_run_band.add(step)
        return step

    def summary() -> dict:
        out = summary_dict(nav.summary())
        out["tuning"] = tuning_dict(nav.config, first_init[0] if first_init else None)
        if one_run_band.n_steps:
            band = one_run_band.band()
            out["nees_one_run_band"] = {"lower95": band.lower, "upper95": band.upper, "median": band.median,
                                        "n_steps": band.n_steps, "effective_steps": band.effective_steps}
        out["psf"] = ({"source": "off"} if not photometry.enabled else
                      {"source": "sequence", **psf.as_dict()} if psf is not None else
                      {"source": FITTED_PSF_SOURCE} if photometry.profile_fit else {"source": "per frame"})
        if stars:
            out["attitude"] = {"source": "stars", "catalogue": catalog.source, "frames_with_measurement": dict(attitude_counts),
                               "stored_fallback_reasons": dict(fallback_reasons)}  # fmt: skip
        return out

    return Pipeline(run_extract, run_measure, run_step, summary, attitude=run_attitude if stars else stored_attitude), body
