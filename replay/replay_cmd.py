"""``opnav replay DATASET.mcap``: extraction → measurement → EKF on every frame, Rerun recording and report.

Defaults with only the dataset: Du's pipeline, the horizon-position measurement, stored attitude,
every frame, the recording written next to the dataset (``DATASET.rrd``) and the report in
``DATASET_report/``.

Times for ``--start``/``--end``: seconds from the first frame (``120``, ``1.5e3``) or an absolute
ISO-8601 UTC time (``2026-03-01T12:00:00``).  ``--frames A:B`` is the half-open index range [A, B)
(either side may be empty).

Exit status: 0 when at least one frame was read (damaged frames are reported, not fatal);
1 when nothing usable was read; 2 for bad arguments, including a selection (``--start`` past the data,
``--frames`` beyond it) that keeps no frame of a readable dataset — then no recording or report is left.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

import numpy as np
from tqdm import tqdm

from opnav.frame import truth_provenance
from opnav.mcap_format import DatasetError, DatasetReader
from opnav.measure.pipeline import PROFILE_FIT_DEFAULT
from opnav.photometry import LAWS

from replay.harness import FrameRow, ReplayResult, RowSpool, Selection, Workers, run_replay
from replay.report import add_verdicts, verdict, write_failure_report, write_report
from replay.stages import (
    ATTITUDES,
    FITTED_PSF_SOURCE,
    LIMB_BIAS_CONSTANT_FRACTION,
    LIMB_BIAS_TAU_S,
    build_pipeline,
    calibrate_psf,
)
from replay.staging import Staged

MEASUREMENTS = ("los-diameter", "pixel", "horizon")
WEB_PORT = 9090  # --serve-web: HTTP port of the web viewer (Rerun's default)
DEFAULT_WORKERS = 2
"""``--workers`` default: two forked processes run extraction and measurement of the next frames
(4 in flight) while this one decodes, filters and logs.  With logging to a file at 1024² it was the
fastest of 0, 1 and 2 processes and 2 threads in every paired run here: 37.1 frames/s against 32.6
with one process at load 1.2–1.3, +1 % to +34 % at load 2–8 (``docs/results/replay.md``)."""


@dataclass(frozen=True)
class ReplayOptions:
    """Everything ``opnav replay`` takes besides the dataset path."""

    method: str = "du"
    measurement: str = "horizon"
    attitude: str = "stored"
    photometric: bool = True
    reflectance: str = "dataset"
    profile_fit: bool = PROFILE_FIT_DEFAULT
    psf_per_frame: bool = False
    selection: Selection = Selection()
    start: str | None = None
    end: str | None = None
    image_every: int = 1
    bias_tau_s: float = LIMB_BIAS_TAU_S
    bias_constant_fraction: float = LIMB_BIAS_CONSTANT_FRACTION

    def as_dict(self) -> dict:
        sel = self.selection
        frames = f"{'' if sel.frame_start is None else sel.frame_start}:{'' if sel.frame_end is None else sel.frame_end}"
        return {
            "method": self.method,
            "measurement": self.measurement,
            "attitude": self.attitude,
            "photometric": self.photometric,
            "reflectance": self.reflectance,
            "profile_fit": self.profile_fit,
            "psf": FITTED_PSF_SOURCE if self.photometric and self.profile_fit else
                   "per frame" if self.psf_per_frame else "sequence",
            "frames": frames,
            "start": self.start,
            "end": self.end,
            "every": sel.every,
            "image_every": self.image_every,
            "bias_tau_s": self.bias_tau_s,
            "bias_constant_fraction": self.bias_constant_fraction,
        }


def parse_frames(text: str) -> tuple[int | None, int | None]:
    """``A:B`` → (A, B) with empty sides as None."""
    if ":" not in text:
        raise argparse.ArgumentTypeError(f"--frames expects A:B (half-open index range), got {text!r}")
    a, b = text.split(":", 1)
    try:
        return (int(a) if a.strip() else None, int(b) if b.strip() else None)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--frames expects integer indices A:B, got {text!r}") from None


def parse_time(text: str | None, t_first_ns: int) -> int | None:
    """Seconds from the first frame, or an ISO-8601 UTC time, to absolute ns."""
    if text is None:
        return None
    try:
        return t_first_ns + int(round(float(text) * 1e9))
    except ValueError:
        pass
    try:
        return int(np.datetime64(text.rstrip("Z"), "ns").astype(np.int64))
    except ValueError:
        raise ValueError(f"--start/--end: {text!r} is neither seconds from the first frame nor an ISO-8601 UTC time") from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="dataset MCAP file (see datasets/README.md)")
    parser.add_argument("--method", default="du", help="limb extraction method (du, canny, …; default du)")
    parser.add_argument("--measurement", choices=MEASUREMENTS, default="horizon", help="EKF measurement model (default horizon)")
    parser.add_argument("--no-photometric", dest="photometric", action="store_false",
                        help="no photometric limb-offset correction (it is on by default)")
    parser.add_argument("--reflectance", default="dataset", choices=("dataset", "estimate", *LAWS),
                        help="reflectance law of the correction: the dataset's stated one, else estimated from each "
                             "image (dataset, the default); estimate; or a law at its default parameters")
    parser.add_argument("--profile-fit", action=argparse.BooleanOptionalAction, default=PROFILE_FIT_DEFAULT,
                        help="place the limb by the maximum-likelihood fit of the modelled limb profile to the pixels "
                             "(opnav.limb.profile_fit) rather than by moving the operator's points by the offset model "
                             f"(default {'on' if PROFILE_FIT_DEFAULT else 'off'})")
    parser.add_argument("--psf-per-frame", action="store_true",
                        help="solve the PSF of the correction on every frame (default: once, from the first frames "
                             "of the dataset, replay.stages.calibrate_psf)")
    out = parser.add_mutually_exclusive_group()
    out.add_argument("--rrd", type=Path, help="write the Rerun recording here (default: DATASET.rrd)")
    out.add_argument("--spawn", action="store_true", help="stream to a newly spawned native Rerun viewer")
    out.add_argument("--serve-web", action="store_true", help="serve the recording to a web viewer (gRPC + HTTP)")
    parser.add_argument("--report", type=Path, help="report directory (default: DATASET_report/)")
    parser.add_argument("--start", help="first time to replay: seconds from the first frame or ISO-8601 UTC")
    parser.add_argument("--end", help="last time to replay: seconds from the first frame or ISO-8601 UTC")
    parser.add_argument("--frames", type=parse_frames, help="frame index range A:B (half-open)")
    parser.add_argument("--every", type=int, default=1, help="replay every N-th frame (default 1)")
    parser.add_argument("--image-every", type=int, default=1, help="log the raw image every N-th replayed frame (default 1)")
    parser.add_argument("--attitude", choices=ATTITUDES, default="stored", help="camera attitude source (default stored)")
    parser.add_argument("--bias-tau", dest="bias_tau_s", type=float, default=LIMB_BIAS_TAU_S,
                        help="limb-offset bias states: Gauss–Markov correlation time, s (inf: a random constant; "
                             f"default {LIMB_BIAS_TAU_S:g}, from `opnav calibrate-bias`)")
    parser.add_argument("--bias-constant-fraction", type=float, default=LIMB_BIAS_CONSTANT_FRACTION,
                        help="limb-offset bias states: fraction of each offset variance constant over the pass, [0, 1) "
                             f"(default {LIMB_BIAS_CONSTANT_FRACTION:g}, from `opnav calibrate-bias`)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--no-plots", action="store_true", help="no PNG plots in the report (metrics, CSV and report.md only)")
    parser.add_argument(
        "--workers", type=int, default=DEFAULT_WORKERS,
        help=f"processes running extraction + measurement ahead of the filter (0 = in-process; default {DEFAULT_WORKERS})",
    )  # fmt: skip


class Progress:
    """tqdm bar with frames/s and the running error (centre px; EKF position once available)."""

    def __init__(self, enabled: bool, total: int | None = None) -> None:
        self.bar = tqdm(total=total, unit="frame", disable=not enabled, dynamic_ncols=True, file=sys.stderr)

    def __call__(self, row: FrameRow) -> None:
        self.bar.update(1)
        post = {"status": row.status}
        if np.all(np.isfinite(row.center_error_px)):
            post["centre_err_px"] = f"{np.linalg.norm(row.center_error_px):.3f}"
        if np.all(np.isfinite(row.position_error_m)):
            post["pos_err_m"] = f"{np.linalg.norm(row.position_error_m):.3g}"
        self.bar.set_postfix(post, refresh=False)

    def close(self) -> None:
        self.bar.close()


def open_sink(rec, args_rrd: Path | None, *, spawn: bool, serve_web: bool, blueprint) -> str:
    """Attach the recording to its sink; returns a human description of where it goes."""
    if spawn:
        rec.spawn(default_blueprint=blueprint)
        return "a spawned Rerun viewer"
    if serve_web:
        import rerun as rr

        url = rec.serve_grpc(default_blueprint=blueprint)
        rr.serve_web_viewer(web_port=WEB_PORT, connect_to=url, open_browser=False)
        viewer = f"http://localhost:{WEB_PORT}/?url={quote(url, safe='')}"
        return f"the web viewer at {viewer} (add &renderer=webgl without a GPU); keep this process running, Ctrl-C to stop"
    args_rrd.parent.mkdir(parents=True, exist_ok=True)
    rec.save(args_rrd, default_blueprint=blueprint)
    return str(args_rrd)


@dataclass(frozen=True)
class ReplayOutcome:
    """What :func:`replay_dataset` produced: the result, the metrics and where the outputs went."""

    result: ReplayResult
    metrics: dict
    report_dir: Path
    recording: str
    error: str = ""


def replay_dataset(
    dataset: Path,
    options: ReplayOptions,
    *,
    rrd: Path | None = None,
    report_dir: Path | None = None,
    spawn: bool = False,
    serve_web: bool = False,
    progress: bool = True,
    plots: bool = True,
    workers: Workers = Workers(DEFAULT_WORKERS),
) -> ReplayOutcome:
    """Open, replay, log and report one dataset (the body of ``opnav replay``; also used by ``opnav demo``).

    A file that cannot be opened at all still gets a report (zero frames, the error in
    ``metrics["error"]``); it is returned with ``error`` set instead of raising.  ``workers`` only
    changes where extraction and measurement run, never the outputs (except stage times).
    The report folder and the recording are written under hidden temporary names beside their
    targets and moved into place only when the run completes (:class:`replay.staging.Staged`): an
    interrupted or failed run leaves the previous report and recording as they were.
    """
    dataset = Path(dataset)
    rrd = dataset.with_suffix(".rrd") if rrd is None else Path(rrd)
    report_dir = dataset.with_name(dataset.stem + "_report") if report_dir is None else Path(report_dir)
    staged = Staged(report_dir, None if spawn or serve_web else rrd)
    try:
        outcome = _replay_into(dataset, options, staged.rrd or rrd, staged.report, spawn=spawn, serve_web=serve_web,
                               progress=progress, plots=plots, workers=workers)  # fmt: skip
        staged.commit()
    finally:
        staged.discard()
    result = outcome.result
    if result is not None and result.spool is not None:
        result = dataclasses.replace(result, spool=report_dir)
    recording = str(rrd) if outcome.recording and staged.rrd is not None else outcome.recording
    return dataclasses.replace(outcome, result=result, report_dir=report_dir, recording=recording)


def _replay_into(
    dataset: Path,
    options: ReplayOptions,
    rrd: Path,
    report_dir: Path,
    *,
    spawn: bool,
    serve_web: bool,
    progress: bool,
    plots: bool,
    workers: Workers,
) -> ReplayOutcome:
    """:func:`replay_dataset` with the outputs going to ``rrd`` and ``report_dir`` as given."""
    from replay import rerun_log  # rerun only when a replay logs: ``import replay.replay_cmd`` stays without it
    try:
        reader = DatasetReader(dataset)
    except DatasetError as exc:
        metrics = write_failure_report(report_dir, title=str(dataset), error=str(exc), options=options.as_dict())
        return ReplayOutcome(None, metrics, report_dir, "", str(exc))
    pipeline, body = build_pipeline(reader.info, options, psf=dataset_psf(reader, options))
    rec = rerun_log.new_recording(
        "opnav_replay", recording_id=f"{dataset.stem}-{options.method}-{options.measurement}", live=spawn or serve_web
    )
    against = truth_provenance(reader.info).against
    where = open_sink(rec, rrd, spawn=spawn, serve_web=serve_web, blueprint=rerun_log.blueprint(against=against))
    # a live viewer gets every frame at once; a file one chunk per entity per DEFAULT_FRAMES frames (flat memory)
    logger = rerun_log.RecordLogger(rec, image_every=options.image_every, frames_per_chunk=1 if spawn or serve_web else rerun_log.DEFAULT_FRAMES,
                                     body_radius_m=float(max(body.radii_m)), against=against)
    bar = Progress(progress, options.selection.expected_count(reader.summary()["frames_in_index"]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # damage is reported through reader.skipped, once, in the report and the log
        stream = iter(reader)
        first = next(stream, None)
        frames = stream if first is None else itertools.chain([first], stream)
        t_first = first.t_ns if first is not None else 0
        selection = options.selection
        selection = Selection(
            selection.frame_start, selection.frame_end, parse_time(options.start, t_first), parse_time(options.end, t_first), selection.every
        )
        logged_static = False
        if first is not None:
            rerun_log.log_static(rec, reader.info, body, first.camera, source=str(dataset), options=options.as_dict())
            logged_static = True
        result = run_replay(
            reader.info,
            frames,
            pipeline,
            selection=selection,
            skipped=lambda: reader.skipped,
            on_record=logger,
            on_damage=logger.damage,
            progress=bar,
            spool=RowSpool(report_dir),
            workers=workers,
        )
    bar.close()
    if logged_static and result.counts["total"] == 0:
        rec.disconnect()
        _remove_outputs(None if spawn or serve_web else rrd, report_dir)
        raise EmptySelection(f"{dataset}: the selection ({_selection_text(options)}) holds none of its {reader.summary()['frames_read']} "
                             f"readable frames (the first at {np.datetime64(first.t_ns, 'ns').astype('datetime64[ms]')} UTC, index {first.index}); "
                             "nothing was written")  # fmt: skip
    if not logged_static:
        rerun_log.log_damage(rec, f"{dataset}: no readable frame")
    logger.finish()
    metrics = write_report(result, report_dir, title=str(dataset), options=options.as_dict(), reader_summary=reader.summary(), plots=plots)
    if not serve_web:
        rec.disconnect()
    return ReplayOutcome(result, metrics, report_dir, where)


def dataset_psf(reader: DatasetReader, options: ReplayOptions):
    """:func:`replay.stages.calibrate_psf` on the first frames of ``reader``'s dataset (an iteration of its own,
    before the replay's), or None with ``psf_per_frame``."""
    if options.psf_per_frame:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the replay's own pass reports the damage, once
        try:
            return calibrate_psf(iter(reader), reader.info, options)
        except DatasetError:  # the replay's own pass meets the same damage and reports it
            return None


class EmptySelection(ValueError):
    """``--start``/``--end``/``--frames``/``--every`` keep no frame of a readable dataset."""


def _selection_text(options: ReplayOptions) -> str:
    d = options.as_dict()
    parts = [f"--{k} {d[k]}" for k in ("start", "end") if d[k] is not None]
    if d["frames"] != ":":
        parts.append(f"--frames {d['frames']}")
    return ", ".join(parts) or "every frame"


def _remove_outputs(rrd: Path | None, report_dir: Path) -> None:
    """Delete a recording and the streamed rows of a replay that selected no frame (so nothing looks like a result)."""
    if rrd is not None:
        rrd.unlink(missing_ok=True)
    for name in ("frames.csv", "timings.csv"):
        (report_dir / name).unlink(missing_ok=True)
    if report_dir.is_dir() and not any(report_dir.iterdir()):
        report_dir.rmdir()


def options_from_args(args: argparse.Namespace) -> ReplayOptions:
    a, b = args.frames if args.frames else (None, None)
    return ReplayOptions(
        method=args.method,
        measurement=args.measurement,
        attitude=args.attitude,
        photometric=args.photometric,
        reflectance=args.reflectance,
        profile_fit=args.profile_fit,
        psf_per_frame=args.psf_per_frame,
        selection=Selection(frame_start=a, frame_end=b, every=args.every),
        start=args.start,
        end=args.end,
        image_every=args.image_every,
        bias_tau_s=args.bias_tau_s,
        bias_constant_fraction=args.bias_constant_fraction,
    )


def _one_run_band(band: dict | None) -> str:
    """The one-run NEES band (``metrics["nees"]["one_run"]``) and its verdict, or — without one."""
    if band is None:
        return "—"
    return f"{band['lower95']:.3f}–{band['upper95']:.3f}: {verdict(add_verdicts(band))}"


def summary_table(metrics: dict) -> str:
    """Short markdown summary of a replay's metrics (printed by replay and demo)."""

    def f(v, spec=".4g"):
        return "—" if v is None else format(v, spec)

    fr, c = metrics["frames"], metrics["center_error_px"]
    p, frac = metrics["position_error_m"], metrics["position_error_frac_range"]
    rows = [
        ("frames (total / measured / no meas. / gated / unreadable)",
         f"{fr['total']} / {fr['measured']} / {fr['no_measurement']} / {fr['gated']} / {fr['unreadable']}"),
        ("centre error ‖Δ(u,v)‖ mean / RMS / max, px", f"{f(c['mean'])} / {f(c['rms'])} / {f(c['max'])}"),
        ("LOS error RMS, rad", f(metrics["los_error_rad"]["rms"])),
        ("measurement centre NEES mean (2 dof; 95% bounds)",
         f"{f(metrics['measurement_consistency']['center_nees']['mean'], '.3g')} "
         f"({f(metrics['measurement_consistency']['center_nees']['lower95'], '.3f')}–"
         f"{f(metrics['measurement_consistency']['center_nees']['upper95'], '.3f')}): "
         f"{verdict(add_verdicts(metrics['measurement_consistency']['center_nees']))}"),
        ("final EKF position error, m (fraction of range)", f"{f(p['final'])} ({f(frac['final'])})"),
        ("final EKF 1σ / range", f(metrics["position_sigma_frac_range"]["final"])),
        ("mean NEES (95% bounds)",
         f"{f(metrics['nees']['mean'], '.3f')} ({f(metrics['nees']['lower95'], '.3f')}–{f(metrics['nees']['upper95'], '.3f')}): "
         f"{verdict(add_verdicts(metrics['nees']))}"),
        ("mean NEES, one run's band of correlated errors (eq. B1)", _one_run_band(metrics['nees'].get("one_run"))),
        ("throughput, frames/s", f(metrics.get("throughput_fps"), ".1f")),
    ]  # fmt: skip
    lines = ["| quantity | value |", "|---|---|"] + [f"| {k} | {v} |" for k, v in rows]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    try:
        options = options_from_args(args)
    except ValueError as exc:
        print(f"opnav replay: error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        outcome = replay_dataset(
            args.dataset, options, rrd=args.rrd, report_dir=args.report, spawn=args.spawn, serve_web=args.serve_web,
            progress=not args.no_progress, plots=not args.no_plots, workers=Workers(args.workers),
        )  # fmt: skip
    except ValueError as exc:
        print(f"opnav replay: error: {exc}", file=sys.stderr)
        return 2
    if outcome.error:
        print(f"opnav replay: error: {outcome.error}", file=sys.stderr)
        print(f"report (no frames): {outcome.report_dir}", file=sys.stderr)
        return 1
    print(summary_table(outcome.metrics))
    for note in outcome.result.damage:
        print(f"file damage: {note}", file=sys.stderr)
    unreadable = [r for r in outcome.result.iter_rows() if r.status == "unreadable"]
    for r in unreadable[:5]:
        print(f"unreadable frame {r.index if r.index >= 0 else '?'}: {r.reason}", file=sys.stderr)
    if len(unreadable) > 5:
        print(f"… {len(unreadable) - 5} more unreadable frames, all listed in {outcome.report_dir / 'report.md'}", file=sys.stderr)
    print(f"recording: {outcome.recording}\nreport: {outcome.report_dir / 'report.md'}  ({time.perf_counter() - t0:.1f} s)")
    if args.serve_web:
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    if not outcome.result.usable:
        print("opnav replay: error: no usable frame was read", file=sys.stderr)
        return 1
    return 0
