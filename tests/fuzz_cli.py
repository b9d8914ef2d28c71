"""Structure-aware fuzzing of ``opnav simulate``, ``opnav measure`` and ``opnav replay``, in process.

Each target draws a hostile input with hypothesis (a scenario TOML with one value replaced or its
text damaged; an image file damaged and camera JSON / numeric flags replaced; a dataset whose
metadata, times or bytes are damaged), runs the command through ``replay.cli.main`` and classifies
the outcome (:func:`outcome`):

``ok``        exit 0 and the output is what the input holds (simulate: a dataset of exactly the
              frames asked for; replay: the report counts every exposure of the dataset once);
``refused``   exit 1 or 2 (argparse's own usage errors included) with a message naming the file,
              the flag or the key that was wrong;
``uncaught``  any exception out of ``main`` (a traceback for the user);
``nameless``  a refusal whose message does not name what was wrong;
``vanished`` / ``invented``  the output holds fewer / more frames than the input;
``hang``      the command ran longer than the case's time limit.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import signal
import struct
import tomllib
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tomli_w
from hypothesis import strategies as st

REPO = Path(__file__).resolve().parent.parent
HOSTILE_NUMBERS = (0, -1, 1e-300, 1e300, math.nan, math.inf, -math.inf, 2**63, 10**12, 0.5, -0.0)
HOSTILE_VALUES = HOSTILE_NUMBERS + ("x", "", [1, 2], [], {"a": 1}, True, "1e3")


class Hang(Exception):
    pass


@contextlib.contextmanager
def time_limit(seconds: float):
    def on_alarm(signum, frame):
        raise Hang(f"over {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


@dataclass(frozen=True)
class Run:
    rc: int | None
    stderr: str
    exc: BaseException | None


def run_cli(argv: list[str], *, limit_s: float) -> Run:
    """``opnav ARGV`` in process: exit code, stderr, and the exception that escaped, if any."""
    from replay.cli import main

    err = io.StringIO()
    rc, exc = None, None
    with warnings.catch_warnings(), contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        try:
            with time_limit(limit_s):
                rc = main(argv)
        except SystemExit as e:  # argparse: usage error, exit 2, message names the argument
            rc = int(e.code or 0)
            if rc == 2:
                err.write("[argparse usage error]")
        except Hang as e:
            exc = e
        except Exception as e:  # noqa: BLE001 - the oracle classifies every exception
            exc = e
    return Run(rc, err.getvalue(), exc)


def outcome(run: Run, names: tuple[str, ...]) -> tuple[str, str]:
    """Class of a run that is not ``ok``-checked further: ``names`` are the strings of which a
    refusal must mention at least one (the file, the flags and keys that were changed)."""
    if isinstance(run.exc, Hang):
        return "hang", str(run.exc)
    if run.exc is not None:
        return "uncaught", f"{type(run.exc).__name__}: {run.exc}"
    if run.rc in (1, 2):
        if "Traceback" in run.stderr:
            return "uncaught", run.stderr[-300:]
        low = run.stderr.lower()
        if "[argparse usage error]" in run.stderr and "argument" in low:
            return "refused", ""
        return ("refused", "") if any(n.lower() in low for n in names) else ("nameless", run.stderr[-300:])
    if run.rc == 130:
        return "uncaught", "interrupted"
    return ("ok", "") if run.rc == 0 else ("uncaught", f"exit {run.rc}: {run.stderr[-300:]}")


# ---------------------------------------------------------------- simulate
def tiny_scenario(n_frames: int = 2, width: int = 32) -> dict:
    from replay_fixtures import small_scenario_text

    data = tomllib.loads(small_scenario_text(n_frames, width=width, fx=220.0))
    data["stars"]["count"] = 200
    return data


def _paths(d: dict, prefix: tuple = ()) -> list[tuple]:
    out = []
    for k, v in d.items():
        out.append(prefix + (k,))
        if isinstance(v, dict):
            out.extend(_paths(v, prefix + (k,)))
    return out


def scenario_cases(base: dict) -> st.SearchStrategy[tuple]:
    keys = st.sampled_from(_paths(base))
    return st.one_of(
        st.tuples(st.just("set"), keys, st.sampled_from(HOSTILE_VALUES)),
        st.tuples(st.just("set"), keys, st.floats(allow_nan=True) | st.integers(-(2**70), 2**70)),
        st.tuples(st.just("drop"), keys),
        st.tuples(st.just("text_cut"), st.floats(0, 1)),
        st.tuples(st.just("text_flip"), st.floats(0, 1), st.integers(1, 127)),
    )


def scenario_text(base: dict, case: tuple) -> str:
    data = json.loads(json.dumps(base))
    kind = case[0]
    if kind in ("set", "drop"):
        *parents, last = case[1]
        target = data
        for p in parents:
            target = target[p]
        if kind == "drop":
            del target[last]
        else:
            target[last] = case[2]
        return _dump(data)
    text = _dump(data)
    at = int(case[1] * (len(text) - 1))
    if kind == "text_cut":
        return text[:at]
    return text[:at] + chr(ord(text[at]) ^ case[2]) + text[at + 1 :]


def _dump(data: dict) -> str:
    def clean(v):  # TOML has no null; NaN and inf are valid TOML floats
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list):
            return [clean(x) for x in v]
        if isinstance(v, int) and not isinstance(v, bool) and not -(2**63) <= v < 2**63:
            return float(v)
        return v

    return tomli_w.dumps(clean(data))


def run_simulate(base: dict, case: tuple, directory: Path, *, limit_s: float = 60.0) -> tuple[str, str]:
    from opnav.mcap_format import DatasetReader

    scenario = directory / "scenario.toml"
    scenario.write_text(scenario_text(base, case), encoding="utf-8")
    out = directory / "sim.mcap"
    out.unlink(missing_ok=True)
    run = run_cli(["simulate", str(scenario), "-o", str(out), "--no-progress"], limit_s=limit_s)
    leftovers = [p.name for p in directory.iterdir() if p.name.startswith(".sim.mcap")]
    if leftovers:
        return "invented", f"temporary files left: {leftovers}"
    names = (scenario.name, *(str(k) for k in (case[1] if case[0] in ("set", "drop") else ())))
    kind, detail = outcome(run, names)
    if kind != "ok":
        if kind == "refused" and out.exists():
            return "invented", "refused but wrote the output"
        return kind, detail
    try:
        n = tomllib.loads(scenario.read_text(encoding="utf-8"))["time"]["n_frames"]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            reader = DatasetReader(out)
            got = sum(1 for _ in reader)
    except Exception as exc:  # noqa: BLE001
        return "invented", f"output unreadable: {type(exc).__name__}: {exc}"
    if got != n or reader.skipped:
        return ("vanished" if got < n else "invented"), f"{got} frames for n_frames = {n}"
    return "ok", ""


# ---------------------------------------------------------------- measure
def disk_image(path: Path, size: int = 40) -> None:
    """A bright 16-bit disk of radius 12 px, off-centre, on a dark sky, as PNG."""
    from PIL import Image

    v, u = np.mgrid[0:size, 0:size]
    r = np.hypot(u - 21.3, v - 18.7)
    img = (100 + 20000 * np.clip(12.0 - r + 0.5, 0, 1)).astype(np.uint16)
    Image.fromarray(img).save(path)


def camera_json(size: int = 40) -> dict:
    return {"fx": 300.0, "fy": 300.0, "cx": (size - 1) / 2, "cy": (size - 1) / 2, "width": size, "height": size, "dist": [0, 0, 0, 0, 0]}


FLOAT_FLAGS = ("--fx", "--fy", "--cx", "--cy", "--gain", "--edge-blur", "--psf-sigma", "--lunar-lambert-l", "--minnaert-k")
VECTOR_FLAGS = {"--sun-dir": 3, "--body-radii": 3, "--body-quat": 4, "--body-rotation": 9}


def measure_cases() -> st.SearchStrategy[tuple]:
    number = st.sampled_from(HOSTILE_NUMBERS) | st.floats(allow_nan=True, allow_infinity=True) | st.floats(0.01, 10.0)
    image = st.one_of(
        st.just(("intact",)),
        st.just(("intact",)),
        st.just(("intact",)),
        st.tuples(st.just("cut"), st.floats(0, 1)),
        st.tuples(st.just("flip"), st.floats(0, 1), st.integers(1, 255)),
        st.tuples(st.just("junk"), st.binary(max_size=64)),
        st.tuples(st.just("suffix"), st.sampled_from((".jpg", ".fits", ".tif", ".txt", ""))),
    )
    camera = st.one_of(
        st.just(None),
        st.just(None),
        st.just(None),
        st.tuples(st.sampled_from(sorted(camera_json())), st.sampled_from(HOSTILE_VALUES)),
        st.tuples(st.just("text"), st.text(max_size=20)),
    )
    flags = st.lists(
        st.one_of(
            st.tuples(st.sampled_from(FLOAT_FLAGS), number),
            st.sampled_from(sorted(VECTOR_FLAGS)).flatmap(
                lambda f: st.tuples(st.just(f), st.lists(number, min_size=VECTOR_FLAGS[f], max_size=VECTOR_FLAGS[f]))
            ),
            st.tuples(st.just("--body"), st.sampled_from(("Moon", "Mars", "Sun", "Pluto?", ""))),
            st.tuples(st.just("--method"), st.sampled_from(("du", "canny", "zernike", "mortari", "zhang"))),
        ),
        max_size=3,
    )
    return st.tuples(image, camera, st.just([]) | flags, st.booleans())


def _fmt(x: float) -> str:
    return repr(float(x)) if not isinstance(x, str) else x


def run_measure(case: tuple, directory: Path, *, limit_s: float = 60.0) -> tuple[str, str]:
    image_case, camera_case, flags, photometric = case
    png = directory / "disk.png"
    if not png.exists():
        disk_image(png)
    data = png.read_bytes()
    suffix = ".png"
    kind = image_case[0]
    if kind == "cut":
        data = data[: int(image_case[1] * len(data))]
    elif kind == "flip":
        at = int(image_case[1] * (len(data) - 1))
        data = data[:at] + bytes([data[at] ^ image_case[2]]) + data[at + 1 :]
    elif kind == "junk":
        data = image_case[1]
    elif kind == "suffix":
        suffix = image_case[1]
    image = directory / f"image{suffix}"
    for old in directory.glob("image*"):
        old.unlink()
    image.write_bytes(data)
    argv = ["measure", str(image)]
    names = [image.name]
    if camera_case is None:
        argv += ["--camera", str(directory / "camera.json")]
        (directory / "camera.json").write_text(json.dumps(camera_json()))
    elif camera_case[0] == "text":
        (directory / "camera.json").write_text(camera_case[1])
        argv += ["--camera", str(directory / "camera.json")]
        names.append("camera.json")
    else:
        cam = camera_json()
        cam[camera_case[0]] = camera_case[1]
        (directory / "camera.json").write_text(json.dumps(cam, allow_nan=True))
        argv += ["--camera", str(directory / "camera.json")]
        names += [camera_case[0], "camera.json"]
    for flag, value in flags:
        values = value if isinstance(value, list) else [value]
        argv += [flag, *(_fmt(v) for v in values)]
        names += [flag, flag.lstrip("-").replace("-", "_"), flag.lstrip("-").replace("-", " "), flag.split("-")[-1]]
    if not photometric:
        argv.append("--no-photometric")
    argv.append("--json")
    run = run_cli(argv, limit_s=limit_s)
    if run.rc == 1 and run.exc is None and "Traceback" not in run.stderr:
        return "refused", ""  # the extraction failed and said why (exit 1 is a measurement outcome)
    if run.rc == 0 and kind in ("cut", "junk") and len(data) < len(png.read_bytes()):
        return "invented", f"a damaged image ({kind}) was measured"
    return outcome(run, tuple(names))


# ---------------------------------------------------------------- replay
def tiny_dataset(path: Path) -> int:
    """A 2-frame 32² simulated dataset at ``path``; returns its frame count."""
    from opnav.mcap_format import write_dataset
    from opnav.sim.scenario import parse_scenario
    from opnav.sim.simulator import simulate

    info, frames = simulate(parse_scenario(_dump(tiny_scenario()), source="fuzz-tiny"))
    return write_dataset(path, info, frames)


def replay_cases(n_records: int) -> st.SearchStrategy[tuple]:
    return st.one_of(
        st.tuples(st.just("toml"), st.sampled_from(_paths(tiny_scenario())), st.sampled_from(HOSTILE_VALUES)),
        st.tuples(st.just("body"), st.sampled_from(("radii", "gm")), st.sampled_from(HOSTILE_NUMBERS)),
        st.tuples(st.just("time"), st.integers(0, 1), st.sampled_from((0, 1, 2**62, 2**63 - 1, 2**63, 2**64 - 1))),
        st.tuples(st.just("bytes"), st.integers(0, n_records - 1), st.integers(0, 1 << 30), st.integers(1, 255)),
        st.tuples(st.just("cut"), st.floats(0, 1)),
    )


def replay_input(base_path: Path, case: tuple, out: Path) -> int:
    """Write the case's dataset to ``out``; returns the number of exposures it holds (what the
    report must count)."""
    import dataclasses

    from opnav.mcap_format import DatasetReader, write_dataset

    kind = case[0]
    if kind in ("bytes", "cut"):
        data = base_path.read_bytes()
        if kind == "cut":
            out.write_bytes(data[: int(case[1] * len(data))])
        else:
            recs = _records(data)
            start, stop = recs[case[1]]
            at = start + case[2] % (stop - start)
            out.write_bytes(data[:at] + bytes([data[at] ^ case[3]]) + data[at + 1 :])
        return -1  # the reader's own accounting is checked by the reader fuzzer
    reader = DatasetReader(base_path)
    frames = list(reader)
    info = reader.info
    if kind == "toml":
        data = tomllib.loads(info.extra["scenario_toml"])
        *parents, last = case[1]
        target = data
        for p in parents:
            target = target[p]
        target[last] = case[2]
        info = dataclasses.replace(info, extra={**info.extra, "scenario_toml": _dump(data)})
    elif kind == "body":
        value = case[2]
        info = dataclasses.replace(info, radii_m=(value,) * 3) if case[1] == "radii" else dataclasses.replace(info, gm=value)
    elif kind == "time":
        i, t = case[1], case[2]
        from mcap_synth import frame_items, write_raw

        frames[i] = dataclasses.replace(frames[i], t_ns=t)
        write_raw(out, info, frame_items(sorted(frames, key=lambda f: f.t_ns)))  # past the writer's own checks
        return len(frames)
    try:
        write_dataset(out, info, frames)
    except (ValueError, OverflowError, struct.error, TypeError):
        return -2
    return len(frames)


def _records(data: bytes) -> list[tuple[int, int]]:
    out, pos = [], 8
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        out.append((pos, pos + 9 + length))
        if opcode == 0x02:
            break
        pos += 9 + length
    return out


def run_replay(base_path: Path, case: tuple, directory: Path, *, limit_s: float = 120.0) -> tuple[str, str]:
    dataset = directory / "case.mcap"
    n = replay_input(base_path, case, dataset)
    if n == -2:
        return "skipped", ""
    report = directory / "report"
    argv = ["replay", str(dataset), "--no-progress", "--workers", "0", "--no-plots", "--rrd", str(directory / "case.rrd"), "--report", str(report)]
    run = run_cli(argv, limit_s=limit_s)
    names = (dataset.name, "scenario", "metadata", "log_time", "t_ns")
    kind, detail = outcome(run, names)
    if kind != "ok" or n < 0:
        return kind, detail
    metrics = json.loads((report / "metrics.json").read_text())
    total = metrics["frames"]["total"]
    if total != n:
        return ("vanished" if total < n else "invented"), f"report counts {total} of {n} exposures"
    return "ok", ""


__all__ = ["measure_cases", "replay_cases", "run_measure", "run_replay", "run_simulate", "scenario_cases", "tiny_dataset", "tiny_scenario"]
