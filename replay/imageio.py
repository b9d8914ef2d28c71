"""Reading single images for ``opnav measure``: PNG/TIFF (8/16-bit), FITS, JPEG.

Readers: TIFF with ``tifffile``; FITS with ``astropy.io.fits`` (first HDU holding data, BZERO /
BSCALE applied); PNG and JPEG with OpenCV (``IMREAD_UNCHANGED`` keeps 16-bit PNG), falling back
to Pillow.  The values are returned unchanged in their native dtype — no rescaling — so DN keep
their meaning.  Colour images (H, W, 3|4) are converted to luminance (ITU-R BT.601 weights, alpha
dropped; grey images stored as colour keep their native values), since the pipeline is monochrome.

This module does file I/O and belongs at the edge of the library (like ``opnav.mcap_format``);
the algorithms never call it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

SUFFIXES = {
    ".png": "png",
    ".tif": "tiff",
    ".tiff": "tiff",
    ".fits": "fits",
    ".fit": "fits",
    ".fts": "fits",
    ".jpg": "jpeg",
    ".jpeg": "jpeg",
}


class ImageReadError(ValueError):
    """The file could not be read as an image; the message names the file and the cause."""


def _to_mono(arr: NDArray, path: Path) -> NDArray:
    arr = np.squeeze(arr)
    if arr.ndim == 3 and arr.shape[-1] in (3, 4):
        if np.array_equal(arr[..., 0], arr[..., 1]) and np.array_equal(arr[..., 0], arr[..., 2]):
            return arr[..., 0]  # grey stored as colour (common for JPEG): keep the native DN
        rgb = arr[..., :3].astype(np.float64)
        return rgb @ np.array([0.299, 0.587, 0.114])
    if arr.ndim != 2:
        raise ImageReadError(f"{path}: expected a 2-D monochrome (or RGB) image, got array shape {arr.shape}")
    return arr


def _read_fits(path: Path) -> NDArray:
    from astropy.io import fits

    with fits.open(path, memmap=False) as hdul:
        for hdu in hdul:
            if hdu.data is not None:
                return np.asarray(hdu.data)
    raise ImageReadError(f"{path}: the FITS file has no HDU with image data")


def _check_intact(path: Path, kind: str) -> None:
    """Refuse a damaged PNG or JPEG: it must end with its end marker, PIL checks the PNG chunk CRCs
    and fails on a truncated file (OpenCV would decode what is there and fill the rest with zeros)."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            im.verify()
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        if isinstance(exc, UnidentifiedImageError):
            raise ImageReadError(f"{path}: not a readable {kind.upper()} image ({exc})") from None
        raise ImageReadError(f"{path}: damaged {kind.upper()} file ({type(exc).__name__}: {exc})") from None
    with open(path, "rb") as f:
        f.seek(max(0, path.stat().st_size - 64))
        tail = f.read()
    end = {"png": b"IEND\xaeB`\x82", "jpeg": b"\xff\xd9"}[kind]
    if not tail.rstrip(b"\0").endswith(end):
        raise ImageReadError(f"{path}: truncated {kind.upper()} file (it does not end with the {kind.upper()} end marker)")
    try:
        with Image.open(path) as im:
            im.load()
    except (OSError, SyntaxError, ValueError) as exc:
        raise ImageReadError(f"{path}: damaged or truncated {kind.upper()} file ({type(exc).__name__}: {exc})") from None


def _read_raster(path: Path, kind: str) -> NDArray:
    import cv2

    _check_intact(path, kind)
    arr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if arr is not None:
        if arr.ndim == 3:
            arr = arr[..., [2, 1, 0] + ([3] if arr.shape[-1] == 4 else [])]  # OpenCV's BGR → RGB
        return arr
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            return np.asarray(im)
    except (UnidentifiedImageError, OSError) as exc:
        raise ImageReadError(f"{path}: not a readable {kind.upper()} image ({exc})") from None


def read_image(path: str | Path) -> NDArray:
    """Read a monochrome image as a 2-D array of DN in its native dtype (float64 for colour input).

    Raises
    ------
    ImageReadError
        The file is missing, has an unsupported suffix, or cannot be decoded (message names it).
    """
    path = Path(path)
    if not path.is_file():
        raise ImageReadError(f"{path}: no such file")
    kind = SUFFIXES.get(path.suffix.lower())
    if kind is None:
        raise ImageReadError(f"{path}: unsupported image type {path.suffix!r}; use one of {', '.join(sorted(SUFFIXES))}")
    try:
        if kind == "tiff":
            import tifffile

            arr = tifffile.imread(path)
        elif kind == "fits":
            arr = _read_fits(path)
        else:
            arr = _read_raster(path, kind)
    except ImageReadError:
        raise
    except Exception as exc:  # decoders raise many types; the CLI needs one clear message
        raise ImageReadError(f"{path}: could not be read as {kind.upper()} ({type(exc).__name__}: {exc})") from None
    return _to_mono(np.asarray(arr), path)
