"""FITS header geometry: sunpy's real full-Sun test images; the ingested camera and attitude put every
helioprojective direction where astropy's WCS of the raw header puts it (with the top–bottom flip)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from astropy.io import fits
from astropy.wcs import WCS
from scipy.spatial.transform import Rotation

from opnav.bodies import get_body
from opnav.geometry import conic_to_ellipse
from opnav.ingest import IngestError, fits_frames
from opnav.limb import ExtractionConfig
from opnav.measure.pipeline import measure_image

sunpy_test = pytest.importorskip("sunpy.data.test")
ROOT = Path(sunpy_test.rootdir)
FILES = {"aia": (ROOT / "aia_171_level1.fits", {}), "hmi": (ROOT / "resampled_hmi.fits", {"exposure_s": 1.0})}


def _direction(lon_arcsec, lat_arcsec):
    lon, lat = np.radians(np.asarray(lon_arcsec) / 3600.0), np.radians(np.asarray(lat_arcsec) / 3600.0)
    return np.column_stack([np.cos(lat) * np.sin(lon), -np.sin(lat), np.cos(lat) * np.cos(lon)])


@pytest.mark.parametrize("name", sorted(FILES))
def test_header_geometry_matches_astropy_wcs(name):
    path, options = FILES[name]
    info, frames = fits_frames([path], **options)
    frame = next(frames)
    header = fits.getheader(path)
    w = WCS(header)
    lon = np.array([0.0, 500.0, -800.0, 300.0, -950.0])
    lat = np.array([0.0, 300.0, 200.0, -900.0, -100.0])
    x, y = w.wcs_world2pix(lon / 3600.0, lat / 3600.0, 0)  # raw FITS array pixels (0-based), CUNIT deg after set()
    expected = np.column_stack([x, header["NAXIS2"] - 1 - y])
    cam = Rotation.from_quat(frame.q_inertial_from_cam).inv().apply(_direction(lon, lat))
    np.testing.assert_allclose(frame.camera.project(cam), expected, rtol=0, atol=1e-6)
    np.testing.assert_allclose(frame.truth.center_px, expected[0], rtol=0, atol=1e-6)
    data = fits.getdata(path).astype(np.float64)
    scale = float(info.extra["fits.dn_scale"])
    np.testing.assert_array_equal(frame.image, np.clip(np.round(np.flipud(np.nan_to_num(data)) * scale), 0, 65535))
    r_header = np.tan(np.radians(header["RSUN_OBS"] / 3600.0)) * frame.camera.fx  # the header's own radius
    assert np.sqrt(np.prod(conic_to_ellipse(frame.truth.limb_conic).semi_axes_px)) == pytest.approx(r_header, abs=0.01)
    assert info.body == "Sun" and info.radii_m[0] == header["RSUN_REF"]


def test_hmi_disk_is_measured_at_the_header_disk_without_reflectance_correction():
    path, options = FILES["hmi"]
    _, frames = fits_frames([path], **options)
    frame = next(frames)
    fm = measure_image(frame.t_ns, frame.image, frame.camera, ExtractionConfig(method="du"), body=get_body("Sun"),
                       R_cam_from_body=frame.R_cam_from_body, sun_dir_cam=frame.sun_dir_cam)
    assert "self-luminous" in fm.photometry and fm.extraction.limb_offsets is None
    truth = conic_to_ellipse(frame.truth.limb_conic)
    assert np.linalg.norm(np.asarray(fm.extraction.fit.ellipse.center_px) - truth.center_px) < 0.5
    assert abs(np.sqrt(np.prod(fm.extraction.fit.ellipse.semi_axes_px)) - np.sqrt(np.prod(truth.semi_axes_px))) < 0.5


def test_header_without_observer_distance_is_named(tmp_path):
    path, _ = FILES["aia"]
    with fits.open(path) as hdul:
        del hdul[0].header["DSUN_OBS"]
        hdul.writeto(tmp_path / "nodist.fits")
    _, frames = fits_frames([tmp_path / "nodist.fits"])
    with pytest.raises(IngestError, match="nodist.fits: no observer distance: the header has neither DSUN_OBS"):
        next(frames)


def test_mirrored_header_is_refused(tmp_path):
    path, _ = FILES["aia"]
    with fits.open(path) as hdul:
        hdul[0].header["CDELT1"] = -hdul[0].header["CDELT1"]
        hdul.writeto(tmp_path / "mirror.fits")
    _, frames = fits_frames([tmp_path / "mirror.fits"])
    with pytest.raises(IngestError, match="mirror.fits: the header's WCS is not a pinhole view"):
        next(frames)
