"""Wire the opnav stages into the replay harness: extraction → measurement → EKF, one frame at a time.

Per frame, with the frame's *stored* (measured) attitude:

1. ``opnav.extraction.extract`` on the raw image with the Sun direction and the body orientation in
   the camera frame (``Frame.sun_dir_cam``, ``Frame.R_cam_from_body``) and the catalogue body;
2. ``opnav.measurement.measure_limb_points`` on all sub-pixel limb points (the horizon solve does
   its own covariance-aware outlier rejection), per-point covariances from the edge-noise model
   with the image noise the segmentation measured plus shot noise when the dataset states the
   sensor gain (:func:`sensor_model`), and the systematic limb-offset consider terms of
   :data:`NOISE_MODEL`;
3. ``filter.ekf.NavFilter.process_frame`` with the chosen measurement model and the dataset's
   attitude-knowledge error (:func:`attitude_sigma`) added to each measurement's covariance.
"""

from __future__ import annotations

import tomllib

import numpy as np

from opnav.bodies import BODIES, Body, body_from_radii
from opnav.extraction import METHODS, ExtractionConfig, extract
from opnav.frame import DatasetInfo, Frame
from opnav.limb_noise import DU_ZERNIKE5_WIDE, EdgeNoiseModel, estimate_noise_dn
from opnav.measurement import Measurement, measure_limb_points

from filter.ekf import NavConfig, NavFilter
from filter.models import ModelKind

from replay.harness import Pipeline

NOISE_MODEL: EdgeNoiseModel = DU_ZERNIKE5_WIDE
"""Limb-point noise model of replay's measurements: the ``du`` model with the systematic limb-offset
consider terms calibrated on rendered wide-field frames of 20–300 px apparent radius."""

MODEL_KINDS = {"los-diameter": ModelKind.LOS_DIAMETER, "pixel": ModelKind.PIXEL_RADIUS, "horizon": ModelKind.POSITION}


def dataset_body(info: DatasetInfo) -> Body:
    """The catalogue body named by the dataset (its stored radii and GM win), or a custom body."""
    known = BODIES.get(info.body.lower())
    if known is None:
        return body_from_radii(info.radii_m, name=info.body or "custom", gm=info.gm)
    return Body(known.name, tuple(info.radii_m), info.gm or known.gm, known.j2, known.reference_radius_m, known.naif_id)


def sensor_model(info: DatasetInfo) -> tuple[float | None, float]:
    """Gain (e⁻/DN) and bias (DN) of the camera, for the shot-noise term of the limb-point covariance.

    From the dataset metadata: ``extra`` keys ``gain_e_per_dn``/``bias_dn``, else the ``[sensor]``
    table of the scenario TOML the simulator embeds (``extra["scenario_toml"]``).  (None, 0) when
    unknown: the limb-point noise is then the background noise alone (overconfident on bright limbs).
    """
    extra = info.extra
    if "gain_e_per_dn" in extra:
        return float(extra["gain_e_per_dn"]), float(extra.get("bias_dn", 0.0))
    try:
        sensor = tomllib.loads(extra.get("scenario_toml", "")).get("sensor", {})
    except tomllib.TOMLDecodeError:
        return None, 0.0
    gain = sensor.get("gain_e_per_dn")
    return (None if gain is None else float(gain)), float(sensor.get("bias_dn", 0.0))


def attitude_sigma(info: DatasetInfo) -> float | tuple[float, float, float]:
    """One-sigma knowledge error of the stored attitude, rad (isotropic, or about camera x, y, z).

    From ``extra["attitude_sigma_rad"]`` (one number or three, comma-separated), else the
    ``[attitude] error_sigma_rad`` of the embedded scenario TOML; 0 (attitude taken as exact) when
    the dataset does not say.  The EKF adds it to each measurement's covariance.
    """
    if "attitude_sigma_rad" in info.extra:
        values = [float(v) for v in info.extra["attitude_sigma_rad"].split(",")]
    else:
        try:
            table = tomllib.loads(info.extra.get("scenario_toml", "")).get("attitude", {})
        except tomllib.TOMLDecodeError:
            return 0.0
        raw = table.get("error_sigma_rad", 0.0)
        values = [float(v) for v in raw] if isinstance(raw, list) else [float(raw)]
    if len(values) not in (1, 3):
        raise ValueError(f"dataset attitude_sigma_rad must be one number or three, got {values!r}")
    return values[0] if len(values) == 1 else (values[0], values[1], values[2])


def check_star_attitude() -> None:
    """``--attitude stars`` needs a star-identification attitude estimator, which opnav does not have yet."""
    raise ValueError(
        "--attitude stars is not available: opnav has no star-identification attitude estimator yet "
        "(stars are rendered and stored as truth, but not matched to a catalogue); use --attitude stored"
    )


def summary_dict(summary) -> dict:
    """JSON-ready view of ``filter.ekf.FilterSummary``."""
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
        "final_x": np.asarray(summary.final_x).tolist(),
    }


def build_pipeline(info: DatasetInfo, options) -> tuple[Pipeline, Body]:
    """The stage callables for ``options`` (a ``replay.replay_cmd.ReplayOptions``) and the dataset's body.

    Raises
    ------
    ValueError
        Unknown ``--method`` or ``--measurement``, or ``--attitude stars``.
    """
    if options.method not in METHODS:
        raise ValueError(f"--method {options.method!r} is not available; choose one of {', '.join(METHODS)}")
    if options.measurement not in MODEL_KINDS:
        raise ValueError(f"--measurement {options.measurement!r} is unknown; choose one of {', '.join(MODEL_KINDS)}")
    if options.attitude == "stars":
        check_star_attitude()
    body = dataset_body(info)
    gain, bias = sensor_model(info)
    config = ExtractionConfig(method=options.method)
    # replay does not smooth, and the summary comes from running sums: keep no step history (flat memory)
    # limb-offset bias states, Gauss–Markov τ = 7,000 s: lag-1 autocorrelation ≈ 0.8 at the flyby's 1,555 s cadence
    nav = NavFilter(
        NavConfig(model=MODEL_KINDS[options.measurement], attitude_sigma_rad=attitude_sigma(info),
                  limb_bias_states=True, limb_bias_tau_s=7000.0),
        body, keep_steps=False,
    )

    def run_extract(frame: Frame):
        return extract(frame.image, frame.camera, config, sun_dir_cam=frame.sun_dir_cam, body=body, R_cam_from_body=frame.R_cam_from_body)

    def run_measure(frame: Frame, extraction) -> Measurement:
        if extraction.limb_points is None or not bool(extraction):
            return Measurement.failure(frame.t_ns, options.method, extraction.status or "failed", extraction.reason or "extraction failed")
        seg = extraction.segmentation
        sky_dn = 0.0 if seg is None else max(seg.background_dn - bias, 0.0)  # signal above the bias off the body
        # methods without a segmentation stage (canny) measure no background noise: estimate it from the image
        noise_dn = extraction.noise_dn if np.isfinite(extraction.noise_dn) else estimate_noise_dn(frame.image)
        return measure_limb_points(
            frame.t_ns, frame.camera, extraction.limb_points, noise_dn=noise_dn, radii_m=body.radii_m,
            R_cam_from_body=frame.R_cam_from_body, noise_model=NOISE_MODEL, gain_e_per_dn=gain, background_dn=sky_dn,
        )  # fmt: skip

    return Pipeline(run_extract, run_measure, nav.process_frame, lambda: summary_dict(nav.summary())), body
