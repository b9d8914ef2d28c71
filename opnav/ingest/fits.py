"""Full-disk solar FITS images → dataset frames, the geometry from the header's WCS (astropy.io.fits/astropy.wcs),
as in SDO (AIA, HMI) and SOHO (EIT) products.

Header → camera (gnomonic, TAN: the plane coordinate is tan θ, so one pixel is CDELT radians at the reference
pixel and the pinhole's focal length is its inverse):

- ``fx, fy = 1 / CDELT1, 1 / CDELT2`` (rad; astropy's ``proj_plane_pixel_scales``, so CD matrices and CUNIT work);
- principal point = the reference pixel ``CRPIX``; the image is flipped top–bottom on ingest, because FITS row 1
  is the *bottom* row and the array as read is the mirror of a pinhole camera's view: u = i − 1 (FITS column i),
  v = NAXIS2 − j (FITS row j), so ``cx = CRPIX1 − 1`` and ``cy = NAXIS2 − CRPIX2``;
- the camera attitude is the rotation that carries each pixel's pinhole ray onto the WCS direction of that
  pixel (Wahba's problem on a 5×5 grid, ``Rotation.align_vectors``), so CROTA/PC rotations and CRVAL pointing
  offsets come from astropy; a header that is no pinhole (mirrored axes) is refused.

The inertial axes of a FITS dataset are the observer's helioprojective axes at each image: x = +HPLN (solar
west), y = −HPLT (south), z = from the observer towards the Sun's centre (right-handed; the Sun's centre is
(HPLN, HPLT) = (0, 0)).  The camera then sits at ``(0, 0, −DSUN_OBS)`` from the Sun's centre (EIT: the norm of
``HEC_X/Y/Z`` km); the Sun's radius is ``RSUN_REF`` (else the catalogue's 695,700 km).  The Sun is
self-luminous: its "Sun direction" is stored as the direction to the observer (zero phase, the whole visible
disk lit), and replay makes no reflectance correction for it (``opnav.bodies.Body.self_luminous``).

Pixel values: FITS data are calibrated floats; the dataset stores whole DN in [0, 65535].  One scale for the
whole set (a power of two, chosen so the brightest pixel of all files fits; 1 when the data are already whole
DN in range) multiplies the data, which are then rounded and negative values clipped to 0: ``fits.dn_scale``
in the metadata.  Times: ``DATE-OBS`` (UTC, the exposure's start) plus half of ``EXPTIME``.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
from astropy.io import fits
from astropy.utils.exceptions import AstropyWarning
from astropy.wcs import WCS
from astropy.wcs.utils import proj_plane_pixel_scales
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from opnav.bodies import Body, get_body
from opnav.camera import Camera
from opnav.frame import DatasetInfo, Frame
from opnav.ingest.common import FrameGeometry, IngestError, ingest_info, make_frame, utc_to_ns

F64 = NDArray[np.float64]

PINHOLE_TOL_RAD = 1e-6
"""Largest residual of the attitude solve (rad) for a header to count as a pinhole camera."""
LEGACY_CTYPES = {"SOLAR-X": "HPLN-TAN", "SOLAR-Y": "HPLT-TAN"}
"""Old solar axis names (EIT) and the helioprojective TAN axes they stand for (arcsec, as sunpy reads them)."""


def _open(path: Path) -> tuple[fits.Header, NDArray]:
    """Header and data of the first HDU that holds an image."""
    if not Path(path).is_file():
        raise IngestError(f"{path}: no such FITS file")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", AstropyWarning)
            with fits.open(path, memmap=False) as hdul:
                for hdu in hdul:
                    if hdu.data is not None and hdu.data.ndim == 2:
                        return hdu.header.copy(), np.asarray(hdu.data)
    except OSError as exc:
        raise IngestError(f"{path}: not a readable FITS file ({exc})") from None
    raise IngestError(f"{path}: no 2-D image HDU")


def _wcs(header: fits.Header, path: Path, binning: float) -> WCS:
    """The celestial WCS of the header, legacy axis names mapped, CDELT scaled by ``binning``."""
    h = header.copy()
    for axis in (1, 2):
        ctype = str(h.get(f"CTYPE{axis}", "")).strip().upper()
        if ctype in LEGACY_CTYPES:
            h[f"CTYPE{axis}"] = LEGACY_CTYPES[ctype]
            h.setdefault(f"CUNIT{axis}", "arcsec")
        if f"CDELT{axis}" in h:
            h[f"CDELT{axis}"] = float(h[f"CDELT{axis}"]) * binning
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", AstropyWarning)
            w = WCS(h, naxis=2)
    except Exception as exc:  # astropy raises several types for a bad WCS; one clear message
        raise IngestError(f"{path}: the header's WCS cannot be read ({type(exc).__name__}: {exc})") from None
    if not (w.wcs.ctype[0].startswith("HPLN") and w.wcs.ctype[1].startswith("HPLT")):
        raise IngestError(f"{path}: CTYPE1/CTYPE2 are {w.wcs.ctype[0]!r}/{w.wcs.ctype[1]!r}; helioprojective "
                          "HPLN-TAN/HPLT-TAN (or Solar-X/Solar-Y) axes are needed")
    return w


def _direction(lon_deg: F64, lat_deg: F64) -> F64:
    """Unit vectors (N, 3) of helioprojective (HPLN, HPLT) in the dataset's axes (west, south, Sun-ward)."""
    lon, lat = np.radians(lon_deg), np.radians(lat_deg)
    return np.column_stack([np.cos(lat) * np.sin(lon), -np.sin(lat), np.cos(lat) * np.cos(lon)])


def header_camera(header: fits.Header, w: WCS, path: Path) -> Camera:
    """The pinhole camera of the header (module docstring)."""
    width, height = int(header["NAXIS1"]), int(header["NAXIS2"])
    scale_rad = np.radians(proj_plane_pixel_scales(w.celestial))
    crpix = w.wcs.crpix
    try:
        return Camera(float(1.0 / scale_rad[0]), float(1.0 / scale_rad[1]), float(crpix[0] - 1.0), float(height - crpix[1]),
                      width, height)
    except ValueError as exc:
        raise IngestError(f"{path}: the header's plate scale gives no camera ({exc})") from None


def header_attitude(w: WCS, camera: Camera, path: Path) -> F64:
    """q_inertial_from_cam (x, y, z, w) carrying pinhole rays onto the WCS directions of a 5×5 pixel grid."""
    u, v = np.meshgrid(np.linspace(0, camera.width - 1, 5), np.linspace(0, camera.height - 1, 5))
    u, v = u.ravel(), v.ravel()
    lon, lat = w.celestial.wcs_pix2world(u, camera.height - 1 - v, 0)
    world = _direction(np.asarray(lon), np.asarray(lat))
    rays = camera.pixel_to_ray(np.column_stack([u, v]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # a mirrored header is reported below, by its residual
        R, _ = Rotation.align_vectors(world, rays)
    residual = float(np.max(np.linalg.norm(R.apply(rays) - world, axis=1)))
    if residual > PINHOLE_TOL_RAD:
        raise IngestError(f"{path}: the header's WCS is not a pinhole view (attitude residual {residual:.3g} rad; "
                          "mirrored axes, e.g. a negative CDELT1, or a non-TAN projection)")
    return R.as_quat()


def observer_distance_m(header: fits.Header, path: Path) -> float:
    """``DSUN_OBS`` (m), else the norm of ``HEC_X, HEC_Y, HEC_Z`` (km, SOHO)."""
    if "DSUN_OBS" in header:
        return float(header["DSUN_OBS"])
    if all(f"HEC_{a}" in header for a in "XYZ"):
        return float(np.linalg.norm([float(header[f"HEC_{a}"]) for a in "XYZ"]) * 1e3)
    raise IngestError(f"{path}: no observer distance: the header has neither DSUN_OBS nor HEC_X/HEC_Y/HEC_Z")


def sun_body(header: fits.Header) -> Body:
    """The catalogue Sun with radius ``RSUN_REF`` (m) when the header gives it."""
    sun = get_body("Sun")
    if "RSUN_REF" not in header:
        return sun
    r = float(header["RSUN_REF"])
    return Body(sun.name, (r, r, r), sun.gm, sun.j2, r, sun.naif_id, sun.self_luminous)


def header_time_ns(header: fits.Header, path: Path, exposure_s: float) -> int:
    """Mid-exposure time: ``DATE-OBS`` (UTC, the start) + ``exposure_s`` / 2."""
    date = header.get("DATE-OBS") or header.get("DATE_OBS")
    if not date:
        raise IngestError(f"{path}: no DATE-OBS in the header")
    return utc_to_ns(str(date), where=f"{path}: DATE-OBS") + int(round(exposure_s * 0.5e9))


def header_exposure_s(header: fits.Header, path: Path, default: float | None) -> float:
    """``EXPTIME`` (s), else ``default``."""
    value = header.get("EXPTIME", default)
    if value is None:
        raise IngestError(f"{path}: no EXPTIME in the header and no exposure default given (--exposure)")
    if not (np.isfinite(float(value)) and float(value) > 0):
        raise IngestError(f"{path}: EXPTIME is {value!r}, expected a positive number of seconds")
    return float(value)


def dn_scale(files: Sequence[Path]) -> float:
    """One power-of-two scale taking every file's data into whole DN ≤ 65535 (1 when they are already whole DN
    in [0, 65535]); reads the files one at a time."""
    peak, whole = 0.0, True
    for path in files:
        data = _open(Path(path))[1].astype(np.float64)
        finite = data[np.isfinite(data)]
        if finite.size == 0:
            raise IngestError(f"{path}: the image has no finite pixel")
        peak = max(peak, float(finite.max()))
        whole = whole and float(finite.min()) >= 0 and bool(np.array_equal(finite, np.round(finite)))
    if whole and peak <= 65535:
        return 1.0
    if peak <= 0:
        return 1.0
    return float(2.0 ** np.floor(np.log2(65535.0 / peak)))


def to_dn(data: NDArray, scale: float) -> NDArray[np.uint16]:
    """FITS data → stored DN: flipped top–bottom (FITS row 1 is the bottom), × ``scale``, rounded, clipped to
    [0, 65535]; NaN (missing) pixels become 0."""
    values = np.nan_to_num(np.flipud(np.asarray(data, dtype=np.float64)) * scale, nan=0.0)
    return np.clip(np.round(values), 0, 65535).astype(np.uint16)


def fits_geometry(header: fits.Header, path: Path, *, exposure_s: float | None, binning: float) -> FrameGeometry:
    """The geometry one header states (module docstring)."""
    w = _wcs(header, path, binning)
    camera = header_camera(header, w, path)
    exposure = header_exposure_s(header, path, exposure_s)
    distance = observer_distance_m(header, path)
    return FrameGeometry(
        t_ns=header_time_ns(header, path, exposure),
        camera=camera,
        exposure_s=exposure,
        q_inertial_from_cam=header_attitude(w, camera, path),
        q_inertial_from_body=np.array([0.0, 0.0, 0.0, 1.0]),
        sun_dir_inertial=np.array([0.0, 0.0, -1.0]),  # self-luminous: "lit" from the observer's side
        position_m=np.array([0.0, 0.0, -distance]),
    )


def fits_frames(files: Sequence[Path], *, exposure_s: float | None = None, binning: float = 1.0,
                **meta) -> tuple[DatasetInfo, Iterator[Frame]]:
    """Metadata and lazy frames of solar FITS images (in time order); ``meta`` goes to ``ingest_info``.

    ``binning``: the image was resampled by this factor without its CDELT being updated (the sunpy test EIT
    files: 1024² → 128², CDELT still 2.63″), so the plate scale is CDELT × binning.
    """
    files = [Path(f) for f in files]
    if not files:
        raise IngestError("no FITS files given")
    if not (np.isfinite(binning) and binning > 0):
        raise IngestError(f"binning must be a positive number, got {binning!r}")
    header, _ = _open(files[0])
    body = sun_body(header)
    scale = dn_scale(files)
    extra = {"fits.dn_scale": repr(scale), "fits.binning": repr(float(binning)),
             "inertial_axes": "helioprojective of the observer: x solar west, y south, z towards the Sun's centre"}
    info = ingest_info(body, source="fits", name=files[0].stem, extra=extra,
                       truth_source=f"FITS headers ({header.get('TELESCOP', '')} {header.get('INSTRUME', '')})".strip(), **meta)
    return info, _frames(files, body, scale, exposure_s, binning)


def _frames(files: list[Path], body: Body, scale: float, exposure_s: float | None, binning: float) -> Iterator[Frame]:
    for index, path in enumerate(files):
        header, data = _open(path)
        r = sun_body(header).radii_m[0]
        if r != body.radii_m[0]:
            raise IngestError(f"{path}: RSUN_REF {r!r} m differs from the first file's {body.radii_m[0]!r} m")
        geometry = fits_geometry(header, path, exposure_s=exposure_s, binning=binning)
        yield make_frame(index, to_dn(data, scale), geometry, body, where=f"{path} (frame {index})")
