"""Real full-Sun FITS images from sunpy's test data, ingested from their headers (``opnav ingest fits``) and
measured by every extraction method: centre and radius errors against the header.

    python scripts/bench_fits_sun.py [--methods du canny ...]

The files ship in the sunpy wheel (``sunpy.data.test``): SDO/AIA 171 Å level 1 (128²), SDO/HMI continuum
resampled to 100², and the SOHO/EIT 195/171 Å pair resampled to 128² (their CDELT is still the 1024² scale,
so they are ingested once as the header states and once with ``binning = 8``).  The header truth is the
disk of radius RSUN_REF at DSUN_OBS centred where the WCS puts (HPLN, HPLT) = (0, 0); the measurement is
``opnav.measure.pipeline.measure_image`` (what ``opnav measure``/``replay`` run; no reflectance correction
for the self-luminous Sun).  Centre error: measured − header ellipse centre, px; radius error: measured
√(ab) − header √(ab), px; header radius from RSUN_OBS (or EIT's SOLAR_R / binning) beside it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from astropy.io import fits

from opnav.geometry import conic_to_ellipse
from opnav.ingest import fits_frames
from opnav.limb import METHODS, ExtractionConfig
from opnav.measure.pipeline import measure_image


def sunpy_files() -> list[tuple[str, list[Path], dict]]:
    """(label, files, ingest options) of the sunpy test images."""
    import sunpy.data.test

    root = Path(sunpy.data.test.rootdir)
    eit = sorted((root / "EIT").glob("efz*.fits"))
    return [
        ("AIA 171 (SDO)", [root / "aia_171_level1.fits"], {}),
        ("HMI continuum (SDO), resampled", [root / "resampled_hmi.fits"], {"exposure_s": 1.0}),
        ("EIT 195/171 (SOHO), header as is", eit, {}),
        ("EIT 195/171 (SOHO), binning 8", eit, {"binning": 8.0}),
    ]


def header_radius_px(path: Path, camera, binning: float) -> float:
    """The header's own apparent radius in px: RSUN_OBS (arcsec) / plate scale, or SOLAR_R (px) / binning."""
    h = fits.getheader(path)
    if "RSUN_OBS" in h:
        return float(np.tan(np.radians(float(h["RSUN_OBS"]) / 3600.0)) * camera.fx)
    return float(h["SOLAR_R"]) / binning


def rows(methods: list[str]) -> list[tuple[str, str, float, float, dict[str, str]]]:
    """Per image: (set, file, header radius from RSUN_REF/DSUN_OBS px, header's own radius px, {method: cell})
    with cell "Δu, Δv / Δr" in px, or the failure code."""
    out = []
    for label, files, options in sunpy_files():
        info, frames = fits_frames(files, **options)
        for path, frame in zip(files, frames):
            truth = conic_to_ellipse(frame.truth.limb_conic)
            r_true = float(np.sqrt(np.prod(truth.semi_axes_px)))
            cells = {}
            for method in methods:
                fm = measure_image(frame.t_ns, frame.image, frame.camera, ExtractionConfig(method=method),
                                   body=_body(info), R_cam_from_body=frame.R_cam_from_body, sun_dir_cam=frame.sun_dir_cam)
                fit = fm.extraction.fit if fm.extraction else None
                if fit is None:
                    cells[method] = str(fm.extraction.status)
                    continue
                d = np.asarray(fit.ellipse.center_px) - truth.center_px
                r = float(np.sqrt(np.prod(fit.ellipse.semi_axes_px)))
                cells[method] = f"{d[0]:+.2f}, {d[1]:+.2f} / {r - r_true:+.2f}"
            out.append((label, path.name, r_true, header_radius_px(path, frame.camera, options.get("binning", 1.0)), cells))
    return out


def _body(info):
    from opnav.bodies import Body, get_body

    sun = get_body("Sun")
    return Body(sun.name, info.radii_m, sun.gm, sun.j2, info.radii_m[0], sun.naif_id, sun.self_luminous)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    args = parser.parse_args()
    print("Centre error Δu, Δv / radius error Δr (px), measured − header; or the extraction's failure code.\n")
    print("| image | file | header R, px (RSUN_REF, DSUN_OBS) | header's RSUN_OBS or SOLAR_R, px | "
          + " | ".join(args.methods) + " |")
    print("|---|---|---|---|" + "---|" * len(args.methods))
    for label, name, r_true, r_header, cells in rows(args.methods):
        print(f"| {label} | {name} | {r_true:.2f} | {r_header:.2f} | " + " | ".join(cells[m] for m in args.methods) + " |")


if __name__ == "__main__":
    main()
