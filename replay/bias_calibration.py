"""Calibration of the filter's limb-offset bias model (``opnav calibrate-bias``).

The bias states of :mod:`filter.ekf` need two numbers that no single image gives: the Gauss–Markov correlation
time τ of the offsets and the fraction f of their variance that stays constant over a pass.  Both are properties of
the scenes (how fast the terrain at the limb changes, how much of the offset model's error is common to a pass), so
they are fitted on whole sequences:

1. every frame of each dataset is measured once by replay's own stages (:func:`replay.stages.build_pipeline` with
   the dataset's sequence PSF), so the measurements are those ``opnav replay`` filters;
2. for each (τ, f) of a grid the EKF (:func:`replay.stages.nav_config`, NIS gate off) runs over every sequence and
   the score is the innovations' negative log-likelihood, −log L = ½ Σ_k (y_kᵀ S_k⁻¹ y_k + log det 2π S_k) over
   the updates of all sequences (Mehra 1970, "On the identification of variances and adaptive Kalman filtering",
   IEEE TAC 15(2), doi:10.1109/TAC.1970.1099422: the innovation likelihood of the noise parameters).  It needs no
   truth, so it runs on real sequences too;
3. the (τ, f) with the smallest score is the calibration; where a sequence has truth, each (τ, f)'s mean position
   NEES (3 dof) is reported beside it, a check the fit does not use.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from filter.ekf import NavConfig, NavFilter
from opnav.bodies import Body
from opnav.camera import Camera
from opnav.mcap_format import DatasetError, DatasetReader
from opnav.measure.measurement import Measurement
from replay.replay_cmd import ReplayOptions, dataset_psf
from replay.stages import build_pipeline, nav_config

F64 = NDArray[np.float64]

TAU_GRID_S = (500.0, 1000.0, 2000.0, 4000.0, 7000.0, 15000.0, 30000.0, 1e5, float("inf"))
"""Default τ grid, s (inf: a random constant)."""
FRACTION_GRID = (0.0, 0.2, 0.4, 0.6, 0.8)
"""Default constant-fraction grid."""


@dataclass(frozen=True)
class FrameRecord:
    """What the filter needs of one frame (the image is not kept): time, attitude, body orientation, camera, replay's
    measurement (None where it gave none) and the true position (None without truth)."""

    t_ns: int
    q_inertial_from_cam: F64
    q_inertial_from_body: F64
    camera: Camera
    measurement: Measurement | None
    true_position_m: F64 | None


@dataclass(frozen=True)
class MeasuredSequence:
    """One dataset measured once: its frames, its body and replay's filter configuration for it."""

    path: Path
    frames: tuple[FrameRecord, ...]
    body: Body
    config: NavConfig


@dataclass(frozen=True)
class BiasScore:
    """One (τ, f): the innovations' −log L summed over the sequences, the number of updates, and each sequence's mean
    position NEES (NaN without truth)."""

    tau_s: float
    constant_fraction: float
    neg_log_likelihood: float
    n_updates: int
    mean_nees: tuple[float, ...]


def measure_sequence(path: Path, options: ReplayOptions | None = None) -> MeasuredSequence:
    """Every frame of the dataset at ``path`` measured by replay's stages (module notes, step 1) with ``options``
    (default: replay's defaults).

    Raises
    ------
    ValueError
        The dataset cannot be opened, or has no readable frame (the message names the file).
    """
    options = ReplayOptions() if options is None else options
    try:
        reader = DatasetReader(path)
    except DatasetError as exc:
        raise ValueError(str(exc)) from None
    pipeline, body = build_pipeline(reader.info, options, psf=dataset_psf(reader, options))
    records = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for frame in reader:
            measurement = pipeline.measure(frame, pipeline.extract(frame), None)
            truth = None if frame.truth is None else np.asarray(frame.truth.position_m, dtype=np.float64)
            records.append(FrameRecord(frame.t_ns, frame.q_inertial_from_cam, frame.q_inertial_from_body, frame.camera,
                                       measurement if measurement else None, truth))
    if not records:
        raise ValueError(f"{path}: no readable frame to calibrate the bias model on")
    return MeasuredSequence(Path(path), tuple(records), body, nav_config(reader.info, options))


def score(sequences: list[MeasuredSequence], tau_s: float, constant_fraction: float) -> BiasScore:
    """The innovations' −log L of (τ, f) over ``sequences`` with the NIS gate off, and each one's mean NEES (step 2)."""
    nll, n_updates, nees = 0.0, 0, []
    for seq in sequences:
        config = replace(seq.config, gate_probability=1.0, limb_bias_tau_s=tau_s, limb_bias_constant_fraction=constant_fraction)
        nav = NavFilter(config, seq.body, keep_steps=False)
        errors = []
        for rec in seq.frames:
            step = nav.process(rec.t_ns, rec.measurement, rec.q_inertial_from_cam, rec.camera,
                               q_inertial_from_body=rec.q_inertial_from_body)
            if step.status == "updated":
                _, logdet = np.linalg.slogdet(2.0 * np.pi * step.S)
                nll += 0.5 * (step.nis + logdet)
                n_updates += 1
            if step.has_state and rec.true_position_m is not None:
                e = step.x_post[:3] - rec.true_position_m
                errors.append(float(e @ np.linalg.solve(step.P_post[:3, :3], e)))
        nees.append(float(np.mean(errors)) if errors else float("nan"))
    return BiasScore(float(tau_s), float(constant_fraction), nll, n_updates, tuple(nees))


def calibrate(sequences: list[MeasuredSequence], taus_s=TAU_GRID_S, fractions=FRACTION_GRID) -> list[BiasScore]:
    """Every (τ, f) of the grid scored (step 2), best (smallest −log L) first."""
    scores = [score(sequences, tau, f) for tau in taus_s for f in fractions]
    return sorted(scores, key=lambda s: s.neg_log_likelihood)
