"""Study files: TOML → a validated :class:`StudySpec`, and the scenario of each sample.

A study is ``runs`` *samples* of a base scenario crossed with *factor* levels.  Sample i has the noise
seed ``seed + i`` (sensor noise and attitude-knowledge error, as ``opnav montecarlo``) and one draw of
every dispersion; it is simulated once and replayed for every combination of the factors (method ×
measurement model), so a *run* is (sample, method, measurement).

Schema (paths are relative to the study file)::

    [study]
    name = "mars_flyby_small"        # default: file stem
    scenario = "../mars_flyby.toml"  # base scenario (scenario, datasets or both)
    datasets = ["runs/*.mcap"]       # given datasets: paths or globs, each one more sample, replayed as is
    runs = 4                         # simulated samples (default 1 with a scenario); --runs overrides
    seed = 1000                      # sample i: scenario seed = seed + i (default: the scenario's seed)
    [study.overrides]                # fixed changes to the base (dotted scenario keys), e.g. to shrink it
    "time.n_frames" = 6
    [factors]                        # crossed: every sample is replayed with each combination
    method = ["du", "mortari", "zhang"]
    measurement = ["horizon", "pixel"]
    [dispersions]                    # per-sample draws of scenario keys, each from its own stream
    "optics.psf_sigma_px" = { uniform = [0.6, 1.0] }
    "trajectory.periapsis_altitude_m" = { normal = [8.0e6, 2.0e5] }   # [mean, sigma]
    "surface" = { choice = [{ reflectance = "lambert" }, { reflectance = "lunar_lambert" }] }

A ``choice`` of tables merges the chosen table into the scenario table (a reflectance law with its
parameters).  Draws use ``SeedSequence(seed, spawn_key=(i, crc32(key)))``: adding a dispersion changes
no other key's draws.  A numeric draw for a key whose base value is an integer is rounded.

Given datasets (``study.datasets``) are samples too, after the simulated ones: each file is read and
replayed for every cell, keyed by its path (as written) and SHA-256 (hashed here; a resumed study
re-runs a file whose hash changed).  Dispersions apply to the simulated samples only, so a study of
given datasets alone refuses them.
"""

from __future__ import annotations

import copy
import glob
import hashlib
import itertools
import json
import os
import tomllib
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from opnav.limb import METHODS
from opnav.sim.scenario import Scenario, ScenarioError, parse_scenario

from replay.stages import MODEL_KINDS

FACTORS = {"method": tuple(METHODS), "measurement": tuple(MODEL_KINDS)}
"""Factors a study may cross, with their allowed levels."""
DISTRIBUTIONS = ("uniform", "normal", "choice")


class StudyError(ScenarioError):
    """A study file that cannot be used; the message names the file, the key and the value."""


@dataclass(frozen=True)
class GivenDataset:
    """A dataset named by the study file: ``label`` its path as the file gives it (a glob's match: relative to the
    study file; the key in the tables),
    ``path`` resolved, ``sha256`` of its bytes when the study was loaded (``""``: unreadable then, ``error`` why)."""

    label: str
    path: str
    sha256: str
    error: str = ""


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes, read in chunks (raises OSError)."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def given_dataset(label: str, path: Path) -> GivenDataset:
    try:
        return GivenDataset(label, str(path), file_sha256(path))
    except OSError as exc:
        return GivenDataset(label, str(path), "", f"{label}: cannot be read: {exc.strerror or exc}")


@dataclass(frozen=True)
class Dispersion:
    """One dispersed scenario key: ``kind`` in :data:`DISTRIBUTIONS` with its ``args``."""

    key: str
    kind: str
    args: tuple

    @property
    def nominal(self) -> Any:
        """A value the distribution can take (the mean, the low end or the first choice): checks the key at parse time."""
        return copy.deepcopy(self.args[0])

    def draw(self, seed: int, sample: int) -> Any:
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(sample, zlib.crc32(self.key.encode()))))
        if self.kind == "uniform":
            return float(rng.uniform(*self.args))
        if self.kind == "normal":
            return float(rng.normal(*self.args))
        return copy.deepcopy(self.args[int(rng.integers(len(self.args)))])


@dataclass(frozen=True)
class StudySpec:
    """A validated study: base scenario text, samples, factor levels and dispersions."""

    name: str
    source: str
    scenario_path: str
    scenario_text: str
    runs: int
    seed: int
    overrides: tuple[tuple[str, Any], ...]
    factors: tuple[tuple[str, tuple[str, ...]], ...]
    dispersions: tuple[Dispersion, ...]
    datasets: tuple[GivenDataset, ...] = ()

    @property
    def units(self) -> list[str]:
        """The study's samples in table order: ``s00000``… simulated, then ``d00000``… the given datasets."""
        return [f"s{i:05d}" for i in range(self.runs)] + [f"d{j:05d}" for j in range(len(self.datasets))]

    @property
    def cells(self) -> list[dict[str, str]]:
        """Every combination of the factor levels, in file order (e.g. ``{"method": "du", "measurement": "horizon"}``)."""
        names = [n for n, _ in self.factors]
        return [dict(zip(names, levels)) for levels in itertools.product(*(v for _, v in self.factors))]

    def with_runs(self, runs: int) -> StudySpec:
        if not self.scenario_path:
            raise StudyError(f"{Path(self.source).name}: --runs needs a scenario to simulate (study.scenario); this study only replays study.datasets")
        if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
            raise StudyError(f"{Path(self.source).name}: --runs = {runs!r} must be an integer >= 1")
        return StudySpec(**{**self.__dict__, "runs": runs})

    def identity(self) -> str:
        """Hash of everything a run's result depends on except the number of samples (a resumed study must match it)."""
        parts = [self.scenario_text, self.seed, self.overrides, self.factors, [(d.key, d.kind, d.args) for d in self.dispersions]]
        if self.datasets:  # the files' hashes are checked per sample (a changed file re-runs, it is not another study)
            parts.append([d.label for d in self.datasets])
        blob = json.dumps(parts, default=str, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def draws(self, sample: int) -> dict[str, Any]:
        """The dispersion values of ``sample`` (key → value)."""
        return {d.key: d.draw(self.seed, sample) for d in self.dispersions}

    def scenario(self, sample: int, *, nominal: bool = False) -> Scenario:
        """The scenario of ``sample``: base + overrides + its draws (``nominal``: each dispersion's
        :attr:`Dispersion.nominal` instead), seed ``seed + sample``.

        Raises
        ------
        ScenarioError
            A draw the scenario rejects (the message names the key and the drawn value).
        """
        data = tomllib.loads(self.scenario_text)
        draws = {d.key: d.nominal for d in self.dispersions} if nominal else self.draws(sample)
        for key, value in (*self.overrides, *draws.items()):
            _set(data, key, value)
        data["seed"] = self.seed + sample
        return parse_scenario(tomli_w.dumps(data), source=f"{Path(self.scenario_path).name}[sample {sample}]")


def _set(data: dict, key: str, value: Any) -> None:
    *parents, last = key.split(".")
    table = data
    for p in parents:
        table = table.setdefault(p, {})
    if isinstance(value, dict) and isinstance(table.get(last, {}), dict):
        table.setdefault(last, {}).update(value)
        return
    old = table.get(last)
    if isinstance(old, int) and not isinstance(old, bool) and isinstance(value, float):
        value = int(round(value))
    table[last] = value


def _fail(file: str, key: str, value: Any, problem: str) -> StudyError:
    return StudyError(f"{file}: {key} = {json.dumps(value, default=str)} {problem}")


def _check_known(file: str, where: str, data: dict, known: tuple[str, ...]) -> None:
    unknown = sorted(set(data) - set(known))
    if unknown:
        key = f"{where}.{unknown[0]}" if where else unknown[0]
        raise _fail(file, key, data[unknown[0]], f"is not a known key (known: {', '.join(known)})")


def _dispersion(file: str, key: str, value: Any) -> Dispersion:
    where = f"dispersions.{json.dumps(key)}"
    if not isinstance(value, dict) or len(value) != 1 or next(iter(value)) not in DISTRIBUTIONS:
        raise _fail(file, where, value, f"must be a table with one of {', '.join(DISTRIBUTIONS)}")
    kind, args = next(iter(value.items()))
    if kind == "choice":
        if not isinstance(args, list) or not args or len({type(a) for a in args}) != 1:
            raise _fail(file, where, value, "choice must be a non-empty list of values of one type")
        return Dispersion(key, kind, tuple(args))
    ok = isinstance(args, list) and len(args) == 2 and all(isinstance(a, (int, float)) and not isinstance(a, bool) for a in args)
    if not ok or (kind == "uniform" and not args[0] < args[1]) or (kind == "normal" and not args[1] >= 0):
        need = "[low, high] with low < high" if kind == "uniform" else "[mean, sigma] with sigma >= 0"
        raise _fail(file, where, value, f"{kind} must be {need}")
    return Dispersion(key, kind, (float(args[0]), float(args[1])))


def parse_study(text: str, *, source: str) -> StudySpec:
    """Parse study TOML ``text`` from file ``source`` (scenario paths are relative to it).

    Raises
    ------
    StudyError
        Bad TOML, unknown keys, bad factor levels or dispersions; ScenarioError: a base scenario (with
        its overrides, or sample 0's draws) that does not load.
    """
    file = Path(source).name
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"{file}: not valid TOML: {exc}") from None
    _check_known(file, "", data, ("study", "factors", "dispersions"))
    study = data.get("study")
    if not isinstance(study, dict) or not ("scenario" in study or "datasets" in study):
        raise StudyError(f"{file}: [study] with scenario = \"PATH\" and/or datasets = [\"PATH or GLOB\", …] is required")
    _check_known(file, "study", study, ("name", "scenario", "datasets", "runs", "seed", "overrides"))
    datasets = _datasets(file, Path(source).parent, study["datasets"]) if "datasets" in study else ()
    if "scenario" not in study:
        for key in ("runs", "seed", "overrides"):
            if key in study:
                raise _fail(file, f"study.{key}", study[key], "needs a scenario to simulate (study.scenario)")
        dispersed = data.get("dispersions")
        if isinstance(dispersed, dict) and dispersed:
            key = min(dispersed)
            raise _fail(file, f"dispersions.{json.dumps(key)}", dispersed[key], "needs re-simulation, which a given dataset "
                        "(study.datasets) cannot have: add study.scenario to disperse simulated samples")
        study = {**study, "runs": 0, "seed": 0}
        path, scenario_text = "", ""
    else:
        path = (Path(source).parent / study["scenario"]).resolve()
        try:
            scenario_text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise _fail(file, "study.scenario", study["scenario"], f"cannot be read: {exc.strerror or exc}") from None
    runs, seed = study.get("runs", 1), study.get("seed")
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < (0 if path == "" else 1):
        raise _fail(file, "study.runs", runs, "must be an integer >= 1")
    if seed is None:
        seed = parse_scenario(scenario_text, source=str(path)).seed
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise _fail(file, "study.seed", seed, "must be an integer >= 0")
    overrides = study.get("overrides", {})
    if not isinstance(overrides, dict):
        raise _fail(file, "study.overrides", overrides, "must be a table of dotted scenario keys")
    factors_in, dispersions_in = data.get("factors", {}), data.get("dispersions", {})
    for where, table in (("factors", factors_in), ("dispersions", dispersions_in)):
        if not isinstance(table, dict):
            raise _fail(file, where, table, "must be a table")
    _check_known(file, "factors", factors_in, tuple(FACTORS))
    factors = []
    for name in FACTORS:
        levels = factors_in.get(name, ["du"] if name == "method" else ["horizon"])
        if not isinstance(levels, list) or not levels or len(set(map(str, levels))) != len(levels):
            raise _fail(file, f"factors.{name}", levels, "must be a non-empty list of distinct levels")
        for level in levels:
            if level not in FACTORS[name]:
                raise _fail(file, f"factors.{name}", level, f"is not one of {', '.join(FACTORS[name])}")
        factors.append((name, tuple(levels)))
    dispersions = tuple(_dispersion(file, k, v) for k, v in sorted(dispersions_in.items()))
    spec = StudySpec(str(study.get("name", Path(source).stem)), str(source), str(path), scenario_text, runs, seed,
                     tuple(sorted(overrides.items())), tuple(factors), dispersions, datasets)
    if path:
        spec.scenario(0, nominal=True)  # a bad override or dispersion key fails here, with the scenario loader's message
    return spec


def _datasets(file: str, folder: Path, entries: Any) -> tuple[GivenDataset, ...]:
    """``study.datasets``: paths or globs relative to ``folder`` → the files, sorted within each glob, each once.
    A glob matching nothing is an error; a plain path is kept even if it cannot be read (its runs fail)."""
    if isinstance(entries, str):
        entries = [entries]
    if not isinstance(entries, list) or not entries or not all(isinstance(e, str) and e for e in entries):
        raise _fail(file, "study.datasets", entries, "must be a non-empty list of paths or globs (relative to the study file)")
    out: dict[str, Path] = {}
    for entry in entries:
        if glob.has_magic(entry):
            found = sorted(Path(p) for p in glob.glob(str(folder / entry)) if Path(p).is_file())
            if not found:
                raise _fail(file, "study.datasets", entry, f"matches no file in {folder.resolve()}")
            out.update({Path(os.path.relpath(p, folder)).as_posix(): p.resolve() for p in found})
        else:
            out.setdefault(Path(entry).as_posix(), (folder / entry).resolve())
    return tuple(given_dataset(label, p) for label, p in out.items())


def load_study(path: str | Path) -> StudySpec:
    """Read and parse a study file (errors name the file)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise StudyError(f"{path}: cannot read study file: {exc.strerror or exc}") from None
    return parse_study(text, source=str(path))
