"""A tiny scenario (64², 3 frames) shared by the scenario, simulator and CLI tests."""

from pathlib import Path

TINY_TOML = """\
name = "tiny"
seed = 11

[body]
name = "Mars"
pole_ra_rad = 5.544676
pole_dec_rad = 0.923205
spin_rate_radps = 7.088218e-5

[camera]
width = 64
height = 64
fx = 200.0

[time]
start_utc = "2026-10-01T00:00:00Z"
cadence_s = 600.0
n_frames = 3

[trajectory]
type = "hyperbolic"
v_inf_mps = 3000.0
periapsis_altitude_m = 8.0e6
inclination_rad = 2.443461
raan_rad = 1.047198
arg_periapsis_rad = 4.712389
t_periapsis_s = 46180.0

[attitude]
offset_rad = [0.02, -0.01]
error_sigma_rad = 1.0e-4

[sun]
source = "ephemeris"

[surface]
albedo = 0.17

[optics]
aperture_diameter_m = 0.005
supersample = 1
limb_supersample = 4

[sensor]
exposure_s = 1.6e-4
gain_e_per_dn = 8.0

[stars]
enabled = true
count = 3000
mag_min = -7.0
mag_max = -3.0
"""


TINY_TRAJECTORY = """type = "hyperbolic"
v_inf_mps = 3000.0
periapsis_altitude_m = 8.0e6
inclination_rad = 2.443461
raan_rad = 1.047198
arg_periapsis_rad = 4.712389
t_periapsis_s = 46180.0"""
"""The body of TINY_TOML's ``[trajectory]`` table."""


def with_trajectory(lines: str, text: str = TINY_TOML) -> str:
    """``text`` with TINY_TOML's hyperbolic ``[trajectory]`` body replaced by ``lines``."""
    assert TINY_TRAJECTORY in text
    return text.replace(TINY_TRAJECTORY, lines)


def write_tiny(tmp_path: Path, text: str = TINY_TOML, name: str = "tiny.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path
