import re
from pathlib import Path

import numpy as np
import pytest
from scenario_fixtures import TINY_TOML, with_trajectory, write_tiny

from opnav.sim.scenario import ScenarioError, load_scenario, parse_scenario, with_overrides
from opnav.sim.trajectory import HyperbolicFlyby, StraightApproach

DATASETS = Path(__file__).resolve().parents[3] / "datasets"


def test_tiny_scenario_parses_into_typed_values(tmp_path):
    sc = load_scenario(write_tiny(tmp_path))
    assert sc.name == "tiny" and sc.seed == 11
    assert sc.body.name == "Mars"
    assert (sc.camera.width, sc.camera.height, sc.camera.fx, sc.camera.fy) == (64, 64, 200.0, 200.0)
    assert (sc.camera.cx, sc.camera.cy) == (31.5, 31.5)  # image centre by default
    assert sc.time.start_utc == "2026-10-01T00:00:00Z"
    assert sc.time.start_ns == 1790812800 * 10**9
    assert sc.time.t_ns.tolist() == [sc.time.start_ns + k * 600 * 10**9 for k in range(3)]
    assert isinstance(sc.trajectory, HyperbolicFlyby)
    assert sc.trajectory.periapsis_radius_m == pytest.approx(3396.19e3 + 8.0e6)
    assert sc.attitude.error_sigma_rad == (1e-4, 1e-4, 1e-4)
    assert sc.attitude.up_inertial == (0.0, 0.0, 1.0)
    assert sc.optics.limb_supersample == 4 and sc.sensor.gain_e_per_dn == 8.0
    assert sc.surface.albedo == 0.17 and sc.surface.reflectance == "lunar_lambert"  # default kept
    assert sc.stars.enabled and sc.stars.count == 3000 and sc.stars.seed is None
    assert sc.text == TINY_TOML


@pytest.mark.parametrize("name", ["default", "mars_flyby", "moon_approach", "enceladus_crescent"])
def test_shipped_scenarios_parse(name):
    sc = load_scenario(DATASETS / f"{name}.toml")
    assert sc.name == name
    assert sc.time.n_frames >= 3


def test_straight_approach_and_fixed_sun():
    text = with_trajectory(
        """type = "straight"
position_m = [1.0e8, 0.0, 0.0]
velocity_mps = [-2000.0, 10.0, 0.0]
gravity = true""",
    ).replace('source = "ephemeris"', 'source = "fixed"\ndirection = [0.0, 3.0, 4.0]\ndistance_m = 2.2e11')
    sc = parse_scenario(text, source="x.toml")
    assert isinstance(sc.trajectory, StraightApproach)
    assert sc.trajectory.gm == sc.body.gm
    assert sc.sun.direction == pytest.approx((0.0, 0.6, 0.8))
    assert sc.sun.distance_m == 2.2e11


def test_overrides():
    sc = parse_scenario(TINY_TOML, source="tiny.toml")
    sc2 = with_overrides(sc, n_frames=7, seed=3)
    assert sc2.time.n_frames == 7 and sc2.seed == 3 and sc.time.n_frames == 3
    with pytest.raises(ScenarioError, match=re.escape("tiny.toml: --frames = 0 must be an integer >= 1")):
        with_overrides(sc, n_frames=0)


def _sub(old: str, new: str) -> str:
    assert old in TINY_TOML, old
    return TINY_TOML.replace(old, new, 1)


BAD = [
    (_sub("fx = 200.0", "fx = -3"), "tiny.toml: camera.fx = -3 must be > 0"),
    (_sub("fx = 200.0", "fx = 200.0\nfxx = 3"), "tiny.toml: camera.fxx = 3 is not a known key"),
    (_sub("width = 64", "width = 64.5"), "tiny.toml: camera.width = 64.5 must be an integer"),
    (_sub("width = 64\n", ""), "tiny.toml: camera.width is missing (required)"),
    (_sub('name = "Mars"', 'name = "Vulcan"'), 'tiny.toml: body.name = "Vulcan" is not in the catalogue'),
    (_sub('start_utc = "2026-10-01T00:00:00Z"', 'start_utc = "yesterday"'), 'tiny.toml: time.start_utc = "yesterday" must be an ISO 8601'),
    (_sub('start_utc = "2026-10-01T00:00:00Z"', 'start_utc = "2026-10-01T02:00:00+02:00"'), "must be in UTC"),
    (_sub("cadence_s = 600.0", "cadence_s = 0"), "tiny.toml: time.cadence_s = 0 must be >= 1e-06"),
    (_sub("n_frames = 3", "n_frames = 0"), "tiny.toml: time.n_frames = 0 must be >= 1"),
    (_sub('type = "hyperbolic"', 'type = "spiral"'), "tiny.toml: trajectory.type = \"spiral\" must be one of 'hyperbolic', 'straight'"),
    (_sub("v_inf_mps = 3000.0", "v_inf_mps = -1.0"), "tiny.toml: trajectory.v_inf_mps = -1.0 must be >= 1"),
    (_sub("periapsis_altitude_m = 8.0e6", "periapsis_radius_m = 1.0e6"), "trajectory.periapsis_radius_m = 1000000.0 must exceed the body's largest radius"),
    (_sub("periapsis_altitude_m = 8.0e6\n", ""), "needs exactly one of periapsis_altitude_m and periapsis_radius_m"),
    (_sub("inclination_rad = 2.443461", "inclination_rad = 4.0"), "tiny.toml: trajectory.inclination_rad = 4.0 must be <= 3.14159"),
    (_sub("offset_rad = [0.02, -0.01]", "offset_rad = [0.02]"), "tiny.toml: attitude.offset_rad = [0.02] must be a list of 2 finite numbers"),
    (_sub("offset_rad = [0.02, -0.01]", "offset_rad = [2.0, 0.0]"), "attitude.offset_rad = [2.0, 0.0] must be within ±π/2"),
    (_sub("error_sigma_rad = 1.0e-4", "error_sigma_rad = -1.0e-4"), "tiny.toml: attitude.error_sigma_rad = -0.0001 must be in [0, 0.1] rad"),
    (_sub("error_sigma_rad = 1.0e-4", "error_sigma_rad = [1e-4, 2e-4]"), "attitude.error_sigma_rad = [0.0001, 0.0002] must be a list of 3"),
    (_sub("error_sigma_rad = 1.0e-4", 'error_sigma_rad = "big"'), 'tiny.toml: attitude.error_sigma_rad = "big" must be a finite number'),
    (_sub('source = "ephemeris"', 'source = "fixed"'), "tiny.toml: sun.direction is missing (required)"),
    (_sub('source = "ephemeris"', 'source = "fixed"\ndirection = [0, 0, 0]\ndistance_m = 1e11'), "sun.direction = [0, 0, 0] must not be the zero vector"),
    (_sub("albedo = 0.17", "albedo = -0.5"), "tiny.toml: surface.albedo = -0.5 is rejected: SurfaceConfig.albedo must be >= 0"),
    (_sub("albedo = 0.17", 'reflectance = "chalk"'), 'tiny.toml: surface.reflectance = "chalk" is rejected'),
    (_sub("albedo = 0.17", "colour = 3"), "tiny.toml: surface.colour = 3 is not a known key"),
    (_sub("albedo = 0.17", 'reflectance = "minnaert"\nminnaert_k = 1.5'),
     "tiny.toml: surface.minnaert_k = 1.5 is rejected: SurfaceConfig.minnaert_k must be in [0, 1], got 1.5"),
    (_sub("albedo = 0.17", 'reflectance = "minnaert"\nminnaert_k = "steep"'), 'tiny.toml: surface.minnaert_k = "steep" must be a finite number'),
    (_sub("albedo = 0.17", 'reflectance = "lambert"\nminnaert_k = 0.6'),
     'tiny.toml: surface.minnaert_k = 0.6 applies only to reflectance = "minnaert" (here reflectance = "lambert")'),
    (_sub("albedo = 0.17", "single_scattering_albedo = 0.3"),
     'tiny.toml: surface.single_scattering_albedo = 0.3 applies only to reflectance = "hapke" (here reflectance = "lunar_lambert")'),
    (_sub("albedo = 0.17", 'reflectance = "hapke"\nlunar_lambert_L = 0.5'),
     'tiny.toml: surface.lunar_lambert_L = 0.5 applies only to reflectance = "lunar_lambert" (here reflectance = "hapke")'),
    (_sub("albedo = 0.17", 'reflectance = "hapke"\nsingle_scattering_albedo = 0'),
     "tiny.toml: surface.single_scattering_albedo = 0 is rejected: SurfaceConfig.single_scattering_albedo must be in (0, 1]"),
    (_sub("albedo = 0.17", 'reflectance = "hapke"\nasymmetry = -1.0'), "tiny.toml: surface.asymmetry = -1.0 is rejected"),
    (_sub("albedo = 0.17", 'reflectance = "hapke"\nopposition_amplitude = -0.1'), "tiny.toml: surface.opposition_amplitude = -0.1 is rejected"),
    (_sub("albedo = 0.17", 'reflectance = "hapke"\nopposition_width = 0.0'),
     "tiny.toml: surface.opposition_width = 0.0 is rejected: SurfaceConfig.opposition_width must be > 0"),
    (_sub("supersample = 1\n", "supersample = 0\n"), "tiny.toml: optics.supersample = 0 is rejected"),
    (_sub("exposure_s = 1.6e-4", "exposure_s = -1"), "tiny.toml: sensor.exposure_s = -1 is rejected: SensorConfig.exposure_s must be > 0 s"),
    (_sub("gain_e_per_dn = 8.0", "bits = 14"), "tiny.toml: sensor.bits = 14 is rejected"),
    (_sub("gain_e_per_dn = 8.0", "bits = true"), "tiny.toml: sensor.bits = true must be an integer"),
    (_sub("mag_max = -3.0", "mag_max = -8.0"), "tiny.toml: stars.mag_max = -8.0 must be > stars.mag_min = -7"),
    (_sub("count = 3000", "count = -1"), "tiny.toml: stars.count = -1 must be >= 0"),
    (_sub("[stars]", "[star]"), "tiny.toml: star = "),
    (_sub("seed = 11", "seed = -4"), "tiny.toml: seed = -4 must be >= 0"),
    (_sub("seed = 11", "seed = 11\ncamera = 5").replace("[camera]", "[cam]"), "tiny.toml: camera = 5 must be a table"),
    (_sub("fx = 200.0", "fx = 200.0 x"), "tiny.toml: not valid TOML"),
]


@pytest.mark.parametrize("text, message", BAD, ids=[m[:48] for _, m in BAD])
def test_bad_scenarios_name_file_key_and_value(tmp_path, text, message):
    path = write_tiny(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert message in str(info.value)


def test_missing_file_is_named(tmp_path):
    with pytest.raises(ScenarioError, match="nope.toml: cannot read scenario file"):
        load_scenario(tmp_path / "nope.toml")


def test_custom_body_by_radii():
    text = _sub('name = "Mars"\n', 'radii_m = [300.0e3, 250.0e3, 200.0e3]\ngm_m3ps2 = 1.0e10\n').replace(
        'source = "ephemeris"', 'source = "fixed"\ndirection = [1, 0, 0]\ndistance_m = 1.5e11'
    )
    sc = parse_scenario(text, source="c.toml")
    assert sc.body.radii_m == (300e3, 250e3, 200e3) and sc.body.gm == 1e10
    assert np.isclose(sc.trajectory.periapsis_radius_m, 300e3 + 8e6)
    with pytest.raises(ScenarioError, match=re.escape('c.toml: sun.source = "ephemeris" needs a body with a NAIF id')):
        parse_scenario(_sub('name = "Mars"\n', 'radii_m = [3.0e5, 2.5e5, 2.0e5]\ngm_m3ps2 = 1.0e10\n'), source="c.toml")


def test_bare_toml_datetime_is_accepted():
    sc = parse_scenario(_sub('start_utc = "2026-10-01T00:00:00Z"', "start_utc = 2026-10-01T00:00:00.25Z"), source="t.toml")
    assert sc.time.start_ns == 1790812800 * 10**9 + 250_000_000
    assert sc.time.start_utc == "2026-10-01T00:00:00.250000Z"


def test_surface_reflectance_laws_and_their_keys():
    from opnav.photometry import ReflectanceLaw

    sc = parse_scenario(_sub("albedo = 0.17", 'albedo = 0.17\nreflectance = "minnaert"\nminnaert_k = 0.62'), source="m.toml")
    assert sc.surface.reflectance == "minnaert" and sc.surface.law == ReflectanceLaw("minnaert", minnaert_k=0.62)
    sc = parse_scenario(_sub("albedo = 0.17", 'reflectance = "hapke"\nsingle_scattering_albedo = 0.3\nasymmetry = -0.25\n'
                                              "opposition_amplitude = 0.9\nopposition_width = 0.07"), source="h.toml")
    assert sc.surface.law == ReflectanceLaw("hapke", single_scattering_albedo=0.3, asymmetry=-0.25,
                                            opposition_amplitude=0.9, opposition_width=0.07, h_function="2002")
    sc = parse_scenario(_sub("albedo = 0.17", 'reflectance = "hapke"\nsingle_scattering_albedo = 1\nh_function = "1981"'),
                        source="h.toml")
    assert sc.surface.law == ReflectanceLaw("hapke", single_scattering_albedo=1.0, h_function="1981")  # others at defaults
    with pytest.raises(ScenarioError, match=r'h\.toml: surface\.h_function = "1981" applies only to reflectance = "hapke"'):
        parse_scenario(_sub("albedo = 0.17", 'h_function = "1981"'), source="h.toml")
    with pytest.raises(ScenarioError, match=r"SurfaceConfig.h_function must be one of '2002', '1981'"):
        parse_scenario(_sub("albedo = 0.17", 'reflectance = "hapke"\nh_function = "1990"'), source="h.toml")
    sc = parse_scenario(_sub("albedo = 0.17", 'reflectance = "lunar_lambert"\nlunar_lambert_L = 0.4'), source="l.toml")
    assert sc.surface.law == ReflectanceLaw("lunar_lambert", lunar_lambert_L=0.4)


@pytest.mark.parametrize("name", ["default", "mars_flyby", "moon_approach", "enceladus_crescent"])
def test_shipped_scenarios_keep_their_law(name):
    from opnav.photometry import ReflectanceLaw

    sc = load_scenario(DATASETS / f"{name}.toml")
    assert sc.surface.law == ReflectanceLaw(sc.surface.reflectance)  # no law parameters in the shipped files
    assert sc.surface.reflectance in ("lunar_lambert", "lommel_seeliger")


def test_new_laws_render_from_a_scenario():
    """A tiny scenario with each new law renders a lit body; Minnaert k = 1 is Lambert to the bit."""
    from opnav.sim.simulator import plan_simulation, simulate_frame

    def frame(surface: str):
        text = _sub("albedo = 0.17", f"albedo = 0.17\n{surface}").replace("enabled = true", "enabled = false")
        return simulate_frame(plan_simulation(parse_scenario(text, source="t.toml")), 0)

    lam = frame('reflectance = "lambert"')
    assert np.array_equal(frame('reflectance = "minnaert"\nminnaert_k = 1.0').image, lam.image)
    images = {"lambert": lam.image.astype(float)}
    for label, surface in (("minnaert", 'reflectance = "minnaert"\nminnaert_k = 0.6'),
                           ("hapke", 'reflectance = "hapke"\nsingle_scattering_albedo = 0.3\nasymmetry = -0.3')):
        f = frame(surface)
        assert f.image.shape == (64, 64)
        images[label] = f.image.astype(float)
    for label, img in images.items():
        assert np.count_nonzero(img > np.median(img) + 20) > 100, label  # a lit disk (~170 px) above the background
    assert not np.array_equal(images["minnaert"], images["lambert"]) and not np.array_equal(images["hapke"], images["lambert"])


@pytest.mark.parametrize("pattern, replacement, message", [
    (r"n_frames = \d+", "n_frames = 1000000000", "time.n_frames = 1000000000 must be <= 1000000"),
    (r"width = \d+", "width = 100000", "camera.width = 100000 must be <= 16384"),
    (r'start_utc = "[^"]*"', 'start_utc = "9999-01-01T00:00:00Z"', "span of the DE421 ephemeris"),
    (r'start_utc = "[^"]*"', 'start_utc = "1850-01-01T00:00:00Z"', "must be after 1970-01-01"),
])
def test_sizes_counts_and_times_are_refused_before_anything_is_allocated(pattern, replacement, message):
    """issue 16: 100000² tried 74.5 GiB, n_frames 1e9 a MemoryError, year 9999 an OverflowError."""
    text = open(DATASETS / "default.toml").read()
    bad = re.sub(pattern, replacement, text, count=1)
    assert bad != text
    with pytest.raises(ScenarioError, match=re.escape(message)):
        parse_scenario(bad, source="x.toml")


def test_supersampling_beyond_reason_is_refused():
    from opnav.sim.render import OpticsConfig

    with pytest.raises(ValueError, match="OpticsConfig.limb_supersample must be an integer in"):
        OpticsConfig(limb_supersample=1000000)
    with pytest.raises(ValueError, match="OpticsConfig.supersample must be an integer in"):
        OpticsConfig(supersample=1000)
