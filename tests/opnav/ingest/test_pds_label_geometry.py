"""PDS3 and PDS4 products whose labels carry the geometry (written by the test from a simulated pass, no kernels):
the same frames as the simulator's; partial or contradictory label geometry is refused naming file and keyword."""

from __future__ import annotations

import numpy as np
import pytest
from ingest_fixtures import label_vectors, pds3_geometry_lines, simulated_pass, write_pds3, write_pds4
from scipy.spatial.transform import Rotation

from opnav.bodies import get_body
from opnav.ingest import IngestError, pds_frames


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    return simulated_pass(tmp_path_factory.mktemp("pass"))


def _ingest(sim, labels):
    info, frames = pds_frames(labels, camera=sim.frames[0].camera, body=get_body("Mars"))
    return info, list(frames)


def _assert_same(got, want, *, exposure_abs=0.0):
    assert got.t_ns == want.t_ns and got.exposure_s == pytest.approx(want.exposure_s, rel=1e-12, abs=exposure_abs)
    np.testing.assert_array_equal(got.image, want.image)
    assert np.linalg.norm(got.truth.position_m - want.truth.position_m) < 1e-3
    assert np.linalg.norm(got.truth.velocity_mps - want.truth.velocity_mps) < 1e-6
    angle = (Rotation.from_quat(got.q_inertial_from_cam).inv() * Rotation.from_quat(want.truth.q_inertial_from_cam)).magnitude()
    assert angle < 1e-9
    assert np.arccos(min(1.0, float(got.sun_dir_inertial @ want.sun_dir_inertial))) < 1e-9


@pytest.mark.parametrize("pointing", [{"quaternion": True, "angles": True}, {"quaternion": False, "angles": True},
                                      {"quaternion": True, "angles": False}])
def test_pds3_label_geometry_gives_the_simulated_frames(sim, tmp_path, pointing):
    labels = [write_pds3(f, tmp_path, f"img{f.index}", upward=f.index % 2 == 1, doy=f.index == 2,
                         extra=pds3_geometry_lines(f, **pointing)) for f in sim.frames]
    info, frames = _ingest(sim, labels)
    assert info.extra["truth.kind"] == "reconstructed reference" and info.extra["truth.source"] == "PDS label geometry"
    for got, want in zip(frames, sim.frames, strict=True):
        _assert_same(got, want)


def test_pds4_label_geometry_gives_the_simulated_frames(sim, tmp_path):
    labels = [write_pds4(f, tmp_path, f"img{f.index}") for f in sim.frames]
    _, frames = _ingest(sim, labels)
    for got, want in zip(frames, sim.frames, strict=True):
        _assert_same(got, want, exposure_abs=2e-9)


def test_ra_dec_is_the_boresight(sim, tmp_path):
    """Analytic check of the RA/DEC convention: the camera's +z axis points at (RA, DEC)."""
    f = sim.frames[0]
    lines = [line for line in pds3_geometry_lines(f, quaternion=False, angles=True)]
    ra, dec = (float(next(s for s in lines if s.startswith(k)).split("=")[1].split("<")[0]) for k in ("RIGHT_ASC", "DECL"))
    _, (got,) = _ingest(sim, [write_pds3(f, tmp_path, "ra", upward=False, doy=False, extra=lines)])
    z = Rotation.from_quat(got.q_inertial_from_cam).apply([0.0, 0.0, 1.0])
    r, d = np.radians(ra), np.radians(dec)
    np.testing.assert_allclose(z, [np.cos(d) * np.cos(r), np.cos(d) * np.sin(r), np.sin(d)], atol=1e-12)


def _label(sim, tmp_path, name, edit):
    lines = edit(pds3_geometry_lines(sim.frames[0], quaternion=True, angles=True))
    return write_pds3(sim.frames[0], tmp_path, name, upward=False, doy=False, extra=lines)


@pytest.mark.parametrize(("edit", "needle"), [
    (lambda ls: [s for s in ls if not s.startswith("SC_SUN")], "partial: .* but no SC_SUN_POSITION_VECTOR"),
    (lambda ls: [s for s in ls if not s.startswith("TWIST")], "partial: it has RIGHT_ASCENSION, DECLINATION but no TWIST_ANGLE"),
    (lambda ls: [s if not s.startswith("TARGET_CENTER") else "TARGET_CENTER_DISTANCE = 1.0 <KM>" for s in ls],
     "TARGET_CENTER_DISTANCE = 1 km contradicts"),
    (lambda ls: [s if not s.startswith("TWIST") else "TWIST_ANGLE = " + str(float(s.split("=")[1].split("<")[0]) + 1) + " <DEG>"
                 for s in ls], "QUATERNION and RIGHT_ASCENSION/DECLINATION/TWIST_ANGLE disagree"),
    (lambda ls: [s if not s.startswith("SC_TARGET_POSITION") else "SC_TARGET_POSITION_VECTOR = (1.0, 2.0) <KM>" for s in ls],
     "SC_TARGET_POSITION_VECTOR: expected 3 components"),
    (lambda ls: [*ls, "COORDINATE_SYSTEM_NAME = B1950"], "COORDINATE_SYSTEM_NAME = 'B1950'"),
])
def test_partial_or_contradictory_pds3_geometry_is_named(sim, tmp_path, edit, needle):
    _, frames = pds_frames([_label(sim, tmp_path, "bad", edit)], camera=sim.frames[0].camera, body=get_body("Mars"))
    with pytest.raises(IngestError, match=r"bad\.lbl: .*" + needle):
        next(frames)


def test_partial_pds4_geometry_is_named(sim, tmp_path):
    f = sim.frames[0]
    g = label_vectors(f)
    xyz = "".join(f'<geom:{a}_position unit="km">{c!r}</geom:{a}_position>' for a, c in zip("xyz", g["target_km"]))
    geometry = (f"<geom:Geometry><geom:Geometry_Orbiter><geom:Vector_Cartesian_Position_Spacecraft_To_Target>{xyz}"
                "</geom:Vector_Cartesian_Position_Spacecraft_To_Target></geom:Geometry_Orbiter></geom:Geometry>")
    _, frames = pds_frames([write_pds4(f, tmp_path, "half", geometry=geometry)], camera=f.camera, body=get_body("Mars"))
    with pytest.raises(IngestError, match=r"half\.xml: label geometry is partial: .* but no "
                                          r"Vector_Cartesian_Position_Sun_To_Target or Quaternion_Plus_To_From"):
        next(frames)


def test_label_without_geometry_and_no_kernels_is_named(sim, tmp_path):
    label = write_pds3(sim.frames[0], tmp_path, "plain", upward=False, doy=False)
    _, frames = pds_frames([label], camera=sim.frames[0].camera, body=get_body("Mars"))
    with pytest.raises(IngestError, match=r"plain\.lbl \(frame 0, .*\): the label has no geometry keywords and no SPICE"):
        next(frames)
