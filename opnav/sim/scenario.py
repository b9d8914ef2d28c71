"""Scenario files: TOML (``tomllib``) → frozen, validated dataclasses for the simulator.

A scenario fixes everything a simulated dataset depends on, so that (scenario, seed) → bytes.
Values are SI (m, s, rad; key names carry the unit) and every table is checked strictly:
an unknown key, a missing required key or a bad value raises :class:`ScenarioError` whose
message names the file, the key path and the value, e.g.
``mars_flyby.toml: camera.fx = -3 must be > 0``.

Tables
------
top level   ``name`` (default: file stem), ``seed`` (int ≥ 0, default 0)
[body]      ``name`` (catalogue, :mod:`opnav.bodies`) or ``radii_m`` = [a, b, c] (+ ``gm_m3ps2``,
            ``naif_id``); ``pole_ra_rad``, ``pole_dec_rad`` (ICRF pole of body +z, default +z),
            ``prime_meridian_rad``, ``spin_rate_radps``
[camera]    ``width``, ``height``, ``fx`` (px), ``fy`` (default fx), ``cx``, ``cy`` (default the image
            centre), ``dist`` = [k1, k2, p1, p2, k3]
[time]      ``start_utc`` (ISO 8601, UTC), ``cadence_s``, ``n_frames``
[trajectory] ``type = "hyperbolic"``: ``v_inf_mps``, ``periapsis_altitude_m`` or
            ``periapsis_radius_m``, ``inclination_rad``, ``raan_rad``, ``arg_periapsis_rad``,
            ``t_periapsis_s`` (from the start); ``type = "straight"``: ``position_m``,
            ``velocity_mps`` (at the start), ``gravity`` (bool)
[attitude]  ``up`` (inertial vector shown as image-up, default ICRF +z), ``offset_rad`` = [θx, θy]
            (body direction from the boresight), ``offset_rate_radps`` = [θ̇x, θ̇y],
            ``error_sigma_rad`` (1σ knowledge error per camera axis: a number or [σx, σy, σz])
[sun]       ``source = "ephemeris"`` (DE421 at the frame times) or ``"fixed"`` with ``direction``
            (inertial, body → Sun) and ``distance_m``
[surface], [optics], [sensor]  fields of :class:`opnav.sim.render.SurfaceConfig`,
            :class:`opnav.sim.render.OpticsConfig`, :class:`opnav.sim.sensor.SensorConfig`.
            [surface] ``reflectance`` is one of :data:`opnav.photometry.LAWS`; a law's parameters
            may be given only with that law: ``lunar_lambert_L`` ("lunar_lambert"), ``minnaert_k``
            ("minnaert"), ``single_scattering_albedo``, ``asymmetry``, ``opposition_amplitude``,
            ``opposition_width``, ``h_function`` ("2002" or "1981": Hapke's H function) ("hapke");
            omitted ones take their defaults
[stars]     ``enabled``, ``count`` (all-sky), ``mag_min``, ``mag_max``, ``seed`` (default: scenario seed)
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import enum
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from opnav.bodies import Body, body_from_radii, get_body
from opnav.camera import Camera
from opnav.photometry import DEFAULTS, LAW_PARAMETERS
from opnav.sim.pointing import PoleOrientation
from opnav.sim.render import OpticsConfig, SurfaceConfig
from opnav.sim.sensor import SensorConfig
from opnav.sim.trajectory import HyperbolicFlyby, StraightApproach


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names the file, key path and value."""


_MISSING = object()


def _fmt(value: Any) -> str:
    """A value as it reads in TOML (strings quoted, booleans lower case)."""
    try:
        return json.dumps(value, default=str)
    except (TypeError, ValueError):
        return repr(value)


class _Table:
    """One TOML table being read: typed getters that record which keys were used."""

    def __init__(self, data: Any, path: str, file: str) -> None:
        self.file, self.path = file, path
        if not isinstance(data, dict):
            raise ScenarioError(f"{file}: {path or 'top level'} = {_fmt(data)} must be a table")
        self.data = data
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def fail(self, name: str, value: Any, problem: str) -> ScenarioError:
        return ScenarioError(f"{self.file}: {self.key(name)} = {_fmt(value)} {problem}")

    def has(self, name: str) -> bool:
        return name in self.data

    def raw(self, name: str, default: Any = _MISSING) -> Any:
        self.used.add(name)
        if name in self.data:
            return self.data[name]
        if default is _MISSING:
            raise ScenarioError(f"{self.file}: {self.key(name)} is missing (required)")
        return default

    def sub(self, name: str, *, required: bool = False) -> _Table:
        data = self.raw(name, _MISSING if required else {})
        return _Table(data, self.key(name), self.file)

    def number(self, name: str, default: Any = _MISSING, *, lo: float | None = None, lo_open: bool = False,
               hi: float | None = None) -> float:
        value = self.raw(name, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
            raise self.fail(name, value, "must be a finite number")
        if lo is not None and (value <= lo if lo_open else value < lo):
            raise self.fail(name, value, f"must be {'>' if lo_open else '>='} {lo:g}")
        if hi is not None and value > hi:
            raise self.fail(name, value, f"must be <= {hi:g}")
        return float(value)

    def integer(self, name: str, default: Any = _MISSING, *, lo: int | None = None, hi: int | None = None) -> int:
        value = self.raw(name, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(name, value, "must be an integer")
        if lo is not None and value < lo:
            raise self.fail(name, value, f"must be >= {lo}")
        if hi is not None and value > hi:
            raise self.fail(name, value, f"must be <= {hi} (larger would not fit this machine's memory or time)")
        return int(value)

    def boolean(self, name: str, default: Any = _MISSING) -> bool:
        value = self.raw(name, default)
        if not isinstance(value, bool):
            raise self.fail(name, value, "must be true or false")
        return value

    def string(self, name: str, default: Any = _MISSING, *, choices: tuple[str, ...] | None = None) -> str:
        value = self.raw(name, default)
        if not isinstance(value, str):
            raise self.fail(name, value, "must be a string")
        if choices is not None and value not in choices:
            raise self.fail(name, value, f"must be one of {', '.join(map(repr, choices))}")
        return value

    def vector(self, name: str, n: int, default: Any = _MISSING, *, nonzero: bool = False, bound: float | None = None) -> tuple[float, ...]:
        value = self.raw(name, default)
        ok = isinstance(value, (list, tuple)) and len(value) == n and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) for v in value
        )
        if not ok:
            raise self.fail(name, value, f"must be a list of {n} finite numbers")
        if nonzero and not np.any(np.asarray(value, dtype=float)):
            raise self.fail(name, value, "must not be the zero vector")
        if bound is not None and max(abs(float(v)) for v in value) > bound:
            raise self.fail(name, value, f"must have every entry within ±{bound:g}")
        return tuple(float(v) for v in value)

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            name = unknown[0]
            known = ", ".join(sorted(self.used)) or "none"
            raise self.fail(name, self.data[name], f"is not a known key (known keys here: {known})")


@dataclass(frozen=True)
class TimeSpec:
    """Frame times: ``start_ns`` (UTC ns since the Unix epoch) + i · ``cadence_s``, i < ``n_frames``."""

    start_utc: str
    start_ns: int
    cadence_s: float
    n_frames: int

    def frame_t_ns(self, index: int) -> int:
        return self.start_ns + int(round(index * self.cadence_s * 1e9))

    @property
    def t_ns(self) -> np.ndarray:
        return np.array([self.frame_t_ns(i) for i in range(self.n_frames)], dtype=np.int64)


@dataclass(frozen=True)
class AttitudeSpec:
    """Pointing and attitude knowledge: see :mod:`opnav.sim.pointing`."""

    up_inertial: tuple[float, float, float] = (0.0, 0.0, 1.0)
    offset_rad: tuple[float, float] = (0.0, 0.0)
    offset_rate_radps: tuple[float, float] = (0.0, 0.0)
    error_sigma_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class SunSpec:
    """Sun from DE421 (``source = "ephemeris"``) or a fixed inertial direction and distance."""

    source: str = "ephemeris"
    direction: tuple[float, float, float] | None = None
    distance_m: float | None = None


@dataclass(frozen=True)
class StarsSpec:
    """Synthetic background stars: ``count`` over the whole sky, V in [mag_min, mag_max];
    catalogue ``seed`` None means "the scenario seed"."""

    enabled: bool = False
    count: int = 0
    mag_min: float = 4.0
    mag_max: float = 9.0
    seed: int | None = None


@dataclass(frozen=True)
class Scenario:
    """A validated scenario; ``text`` is the TOML source (stored in the dataset's metadata)."""

    name: str
    source: str
    text: str
    seed: int
    body: Body
    pole: PoleOrientation
    camera: Camera
    time: TimeSpec
    trajectory: HyperbolicFlyby | StraightApproach
    attitude: AttitudeSpec
    sun: SunSpec
    surface: SurfaceConfig
    optics: OpticsConfig
    sensor: SensorConfig
    stars: StarsSpec


MAX_IMAGE_SIDE_PX = 16384
"""Largest image side a scenario may ask for (a 16384² float64 frame is 2 GiB before supersampling)."""
MAX_FRAMES = 1_000_000
"""Most frames a scenario may ask for."""
MAX_STARS = 1_000_000
"""Most all-sky catalogue stars a scenario may ask for."""
MAX_DISTANCE_M = 1e13  # ~67 au
MAX_SPEED_MPS = 3e8
MAX_SPAN_S = 1e10  # ~300 years
MAX_RADIUS_M = 1e10
MAX_GM = 1e21  # m³/s² (the Sun's is 1.3e20)
MAX_ATTITUDE_SIGMA_RAD = 0.1
CONFIG_LIMITS = {
    ("optics", "aperture_diameter_m"): (1e-6, 10.0),
    ("optics", "psf_sigma_px"): (0.0, 50.0),
    ("optics", "limb_band_px"): (0.0, 50.0),
    ("optics", "near_limb_band_px"): (0.0, 200.0),
    ("optics", "wavelength_m"): (1e-8, 1e-3),
    ("sensor", "exposure_s"): (1e-9, 1e4),
    ("sensor", "gain_e_per_dn"): (1e-3, 1e6),
    ("sensor", "read_noise_e"): (0.0, 1e6),
    ("sensor", "bias_dn"): (0.0, 65535.0),
    ("sensor", "full_well_e"): (1.0, 1e9),
    ("sensor", "bits"): (1, 16),
    ("sensor", "dark_current_e_per_s"): (0.0, 1e9),
    ("sensor", "hot_pixel_e"): (0.0, 1e9),
    ("sensor", "cosmic_rays_per_frame"): (0.0, 1e4),
    ("sensor", "cosmic_ray_e"): (0.0, 1e9),
    ("sensor", "cosmic_ray_max_length_px"): (0.0, 1e3),
    ("surface", "albedo"): (0.0, 10.0),
    ("surface", "texture_amplitude"): (0.0, 10.0),
    ("surface", "texture_scale"): (0.0, 1e3),
    ("surface", "texture_seed"): (0, 2**63 - 1),
    ("sensor", "hot_pixel_seed"): (0, 2**63 - 1),
}
"""Ranges of the render and sensor keys the simulator supports (beyond them it overflows or would not finish)."""
EPHEMERIS_YEARS = ((1970,), (2053,))
"""Frame times must lie in [1970, 2053): after the Unix epoch (times are ns since 1970) and before the end of
DE421 (2053-10-09)."""


def _utc_to_ns(t: _Table, name: str) -> tuple[str, int]:
    value = t.raw(name)
    if isinstance(value, _dt.datetime):
        moment = value
    elif isinstance(value, str):
        try:
            moment = _dt.datetime.fromisoformat(value)
        except ValueError:
            raise t.fail(name, value, "must be an ISO 8601 UTC time such as \"2026-10-01T00:00:00Z\"") from None
    else:
        raise t.fail(name, value, "must be an ISO 8601 UTC time such as \"2026-10-01T00:00:00Z\"")
    if moment.tzinfo is not None:
        if moment.utcoffset() != _dt.timedelta(0):
            raise t.fail(name, value, "must be in UTC (offset Z or +00:00)")
        moment = moment.replace(tzinfo=None)
    delta = moment - _dt.datetime(1970, 1, 1)
    ns = (delta.days * 86_400 + delta.seconds) * 10**9 + delta.microseconds * 1000
    if ns < 0:
        raise t.fail(name, value, "must be after 1970-01-01")
    return moment.isoformat() + "Z", ns


def _parse_body(t: _Table) -> tuple[Body, PoleOrientation]:
    if t.has("name") and t.has("radii_m"):
        raise t.fail("radii_m", t.data["radii_m"], "cannot be given together with body.name")
    if t.has("radii_m"):
        radii = t.vector("radii_m", 3, bound=MAX_RADIUS_M)
        if min(radii) <= 0:
            raise t.fail("radii_m", list(radii), "must be three positive numbers")
        gm = t.number("gm_m3ps2", 0.0, lo=0.0, hi=MAX_GM)
        body = dataclasses.replace(body_from_radii(radii, gm=gm), naif_id=t.integer("naif_id", 0, lo=0))
    else:
        name = t.string("name")
        try:
            body = get_body(name)
        except ValueError as exc:
            raise t.fail("name", name, f"is not in the catalogue ({exc})") from None
    pole = PoleOrientation(
        pole_ra_rad=t.number("pole_ra_rad", 0.0, lo=-100.0, hi=100.0),
        pole_dec_rad=t.number("pole_dec_rad", np.pi / 2, lo=-np.pi / 2, hi=np.pi / 2),
        prime_meridian_rad=t.number("prime_meridian_rad", 0.0, lo=-100.0, hi=100.0),
        spin_rate_radps=t.number("spin_rate_radps", 0.0, lo=-1.0, hi=1.0),
    )
    t.finish()
    return body, pole


def _parse_camera(t: _Table) -> Camera:
    width = t.integer("width", lo=1, hi=MAX_IMAGE_SIDE_PX)
    height = t.integer("height", lo=1, hi=MAX_IMAGE_SIDE_PX)
    fx = t.number("fx", lo=0.0, lo_open=True)
    fy = t.number("fy", fx, lo=0.0, lo_open=True)
    cx = t.number("cx", (width - 1) / 2.0)
    cy = t.number("cy", (height - 1) / 2.0)
    dist = t.vector("dist", 5, [0.0] * 5, bound=10.0)
    t.finish()
    try:
        return Camera(fx, fy, cx, cy, width, height, dist)
    except ValueError as exc:
        raise ScenarioError(f"{t.file}: [{t.path}] {exc}") from None


def _parse_time(t: _Table) -> TimeSpec:
    start_utc, start_ns = _utc_to_ns(t, "start_utc")
    spec = TimeSpec(start_utc, start_ns, t.number("cadence_s", lo=1e-6, hi=MAX_SPAN_S), t.integer("n_frames", lo=1, hi=MAX_FRAMES))
    t.finish()
    first, last = _dt.datetime(*EPHEMERIS_YEARS[0], 1, 1), _dt.datetime(*EPHEMERIS_YEARS[1], 1, 1)
    end_s = (spec.n_frames - 1) * spec.cadence_s
    begin = _dt.datetime(1970, 1, 1) + _dt.timedelta(microseconds=start_ns // 1000)
    if not (first <= begin and end_s < (last - begin).total_seconds()):
        raise t.fail("start_utc", start_utc, f"with {spec.n_frames} frames every {spec.cadence_s:g} s must lie within "
                                             f"{first.year}–{last.year}, the span of the DE421 ephemeris")
    return spec


def _parse_trajectory(t: _Table, body: Body) -> HyperbolicFlyby | StraightApproach:
    kind = t.string("type", choices=("hyperbolic", "straight"))
    if kind == "hyperbolic":
        if body.gm <= 0:
            raise t.fail("type", kind, f"needs a body with GM > 0 (body {body.name!r} has gm = {body.gm})")
        if t.has("periapsis_altitude_m") == t.has("periapsis_radius_m"):
            raise ScenarioError(f"{t.file}: {t.path} needs exactly one of periapsis_altitude_m and periapsis_radius_m")
        if t.has("periapsis_radius_m"):
            r_p = t.number("periapsis_radius_m", lo=0.0, lo_open=True, hi=MAX_DISTANCE_M)
            if r_p <= max(body.radii_m):
                raise t.fail("periapsis_radius_m", r_p, f"must exceed the body's largest radius {max(body.radii_m):g} m")
        else:
            r_p = max(body.radii_m) + t.number("periapsis_altitude_m", lo=0.0, lo_open=True, hi=MAX_DISTANCE_M)
        spec: HyperbolicFlyby | StraightApproach = HyperbolicFlyby(
            gm=body.gm,
            v_inf_mps=t.number("v_inf_mps", lo=1.0, hi=MAX_SPEED_MPS),
            periapsis_radius_m=r_p,
            inclination_rad=t.number("inclination_rad", 0.0, lo=0.0, hi=np.pi),
            raan_rad=t.number("raan_rad", 0.0, lo=-100.0, hi=100.0),
            arg_periapsis_rad=t.number("arg_periapsis_rad", 0.0, lo=-100.0, hi=100.0),
            t_periapsis_s=t.number("t_periapsis_s", lo=-MAX_SPAN_S, hi=MAX_SPAN_S),
        )
    else:
        gravity = t.boolean("gravity", False)
        if gravity and body.gm <= 0:
            raise t.fail("gravity", gravity, f"needs a body with GM > 0 (body {body.name!r} has gm = {body.gm})")
        spec = StraightApproach(
            t.vector("position_m", 3, nonzero=True, bound=MAX_DISTANCE_M), t.vector("velocity_mps", 3, bound=MAX_SPEED_MPS),
            body.gm if gravity else 0.0,
        )
    t.finish()
    return spec


def _parse_attitude(t: _Table) -> AttitudeSpec:
    sigma_raw = t.raw("error_sigma_rad", 0.0)
    if isinstance(sigma_raw, list):
        sigma = t.vector("error_sigma_rad", 3)
    else:
        sigma = (t.number("error_sigma_rad", 0.0),) * 3
    if min(sigma) < 0 or max(sigma) > MAX_ATTITUDE_SIGMA_RAD:
        raise t.fail("error_sigma_rad", sigma_raw, f"must be in [0, {MAX_ATTITUDE_SIGMA_RAD:g}] rad")
    offset = t.vector("offset_rad", 2, [0.0, 0.0])
    if max(abs(o) for o in offset) >= np.pi / 2:
        raise t.fail("offset_rad", list(offset), "must be within ±π/2 (the body must stay in front of the camera)")
    spec = AttitudeSpec(
        up_inertial=t.vector("up", 3, [0.0, 0.0, 1.0], nonzero=True, bound=1e6),
        offset_rad=offset,
        offset_rate_radps=t.vector("offset_rate_radps", 2, [0.0, 0.0], bound=1.0),
        error_sigma_rad=sigma,
    )
    t.finish()
    return spec


def _parse_sun(t: _Table, body: Body) -> SunSpec:
    source = t.string("source", "ephemeris", choices=("ephemeris", "fixed"))
    if source == "fixed":
        d = np.asarray(t.vector("direction", 3, nonzero=True, bound=1e6))
        spec = SunSpec("fixed", tuple((d / np.linalg.norm(d)).tolist()), t.number("distance_m", lo=0.0, lo_open=True, hi=MAX_DISTANCE_M))
    else:
        if body.naif_id <= 0:
            raise t.fail("source", source, f"needs a body with a NAIF id (body {body.name!r} has none; use \"fixed\")")
        spec = SunSpec("ephemeris")
    t.finish()
    return spec


def _parse_stars(t: _Table) -> StarsSpec:
    enabled = t.boolean("enabled", False)
    mag_min = t.number("mag_min", 4.0, lo=-30.0, hi=30.0)
    mag_max = t.number("mag_max", 9.0, lo=-30.0, hi=30.0)
    if mag_max <= mag_min:
        raise t.fail("mag_max", mag_max, f"must be > stars.mag_min = {mag_min:g}")
    spec = StarsSpec(enabled, t.integer("count", 5000 if enabled else 0, lo=0, hi=MAX_STARS), mag_min, mag_max,
                     t.integer("seed", lo=0) if t.has("seed") else None)
    t.finish()
    return spec


def _coerce_field(t: _Table, field: dataclasses.Field, value: Any) -> Any:
    """A TOML value converted to the type of a config field's default, or a ScenarioError."""
    default = field.default if field.default is not dataclasses.MISSING else None
    if isinstance(default, enum.Enum):
        try:
            return type(default)(value)
        except ValueError:
            choices = ", ".join(repr(m.value) for m in type(default))
            raise t.fail(field.name, value, f"must be one of {choices}") from None
    if isinstance(default, bool):
        return t.boolean(field.name)
    if isinstance(default, int):
        return t.integer(field.name)
    if isinstance(default, float):
        return t.number(field.name)
    if isinstance(default, str):
        return t.string(field.name)
    if isinstance(default, tuple):
        return t.vector(field.name, len(default))
    return value


def _parse_config(t: _Table, cls: type) -> Any:
    """A render/sensor config dataclass from a table: each key must be a field; its own
    validation errors are reported against the key that caused them."""
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    kwargs = {}
    for name, value in t.data.items():
        if name not in fields:
            raise t.fail(name, value, f"is not a known key (known keys here: {', '.join(sorted(fields))})")
        t.used.add(name)
        kwargs[name] = _coerce_field(t, fields[name], value)
        try:
            cls(**{name: kwargs[name]})
        except (ValueError, TypeError) as exc:
            raise t.fail(name, value, f"is rejected: {exc}") from None
        lo, hi = CONFIG_LIMITS.get((t.path, name), (None, None))
        if hi is not None and not lo <= kwargs[name] <= hi:
            raise t.fail(name, value, f"must be in [{lo:g}, {hi:g}] (the range the simulator supports)")
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise ScenarioError(f"{t.file}: [{t.path}] {exc}") from None


def _parse_surface(t: _Table) -> SurfaceConfig:
    """[surface]: a SurfaceConfig, whose law parameters must belong to its ``reflectance`` law."""
    surface = _parse_config(t, SurfaceConfig)
    for name in DEFAULTS:
        if t.has(name) and name not in LAW_PARAMETERS[surface.reflectance]:
            law = next(law for law, params in LAW_PARAMETERS.items() if name in params)
            raise t.fail(name, t.data[name], f'applies only to reflectance = "{law}" (here reflectance = '
                                             f'"{surface.reflectance}")')
    if t.has("h_function") and surface.reflectance != "hapke":
        raise t.fail("h_function", t.data["h_function"], f'applies only to reflectance = "hapke" (here reflectance = '
                                                         f'"{surface.reflectance}")')
    return surface


def parse_scenario(text: str, *, source: str = "<string>") -> Scenario:
    """Parse scenario TOML ``text``; ``source`` (a file name) prefixes every error message.

    Raises
    ------
    ScenarioError
        Bad TOML, unknown or missing keys, bad values.
    """
    label = Path(source).name
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{label}: not valid TOML: {exc}") from None
    top = _Table(data, "", label)
    name = top.string("name", Path(source).stem if source != "<string>" else "scenario")
    seed = top.integer("seed", 0, lo=0)
    body, pole = _parse_body(top.sub("body", required=True))
    scenario = Scenario(
        name=name,
        source=str(source),
        text=text,
        seed=seed,
        body=body,
        pole=pole,
        camera=_parse_camera(top.sub("camera", required=True)),
        time=_parse_time(top.sub("time", required=True)),
        trajectory=_parse_trajectory(top.sub("trajectory", required=True), body),
        attitude=_parse_attitude(top.sub("attitude")),
        sun=_parse_sun(top.sub("sun"), body),
        surface=_parse_surface(top.sub("surface")),
        optics=_parse_config(top.sub("optics"), OpticsConfig),
        sensor=_parse_config(top.sub("sensor"), SensorConfig),
        stars=_parse_stars(top.sub("stars")),
    )
    top.finish()
    return scenario


def load_scenario(path: str | Path) -> Scenario:
    """Read and parse a scenario file (errors name the file)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read scenario file: {exc.strerror or exc}") from None
    return parse_scenario(text, source=str(path))


def with_overrides(scenario: Scenario, *, n_frames: int | None = None, seed: int | None = None) -> Scenario:
    """The scenario with a different frame count and/or seed (the command line's --frames/--seed)."""
    label = Path(scenario.source).name
    if n_frames is not None:
        if isinstance(n_frames, bool) or not isinstance(n_frames, int) or n_frames < 1:
            raise ScenarioError(f"{label}: --frames = {n_frames!r} must be an integer >= 1")
        scenario = dataclasses.replace(scenario, time=dataclasses.replace(scenario.time, n_frames=n_frames))
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ScenarioError(f"{label}: --seed = {seed!r} must be an integer >= 0")
        scenario = dataclasses.replace(scenario, seed=seed)
    return scenario
