"""SPICE kernels written from a simulated pass with spiceypy's writers and text kernels, for the ingest tests.

The pass's geometry goes into: an SPK (type 13, Hermite) of the spacecraft and of the Sun relative to the
target, a CK (type 3) of the spacecraft bus attitude with its text SCLK, an FK placing the camera frame on the
bus with a fixed rotation (so the frame chain is exercised), an IK with the camera's intrinsics, a PCK with
the target's radii, GM and the pole/prime-meridian model the simulator used, and the leap seconds (LSK).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import spiceypy as sp
from ingest_fixtures import Pass
from scipy.spatial.transform import Rotation

SC_ID, SC_NAME = -999, "OPNAV_SIM"
BUS_ID, BUS_FRAME = -999000, "OPNAV_SIM_BUS"
CAM_ID, CAM_FRAME = -999100, "OPNAV_SIM_CAM"
CAM_FROM_BUS_DEG = (30.0, -20.0, 110.0)
"""Fixed camera-from-bus rotation of the FK, Euler angles about axes 1, 2, 3 (TKFRAME ANGLES)."""
TARGET_VELOCITY_KMS = np.array([-12.0, 20.0, 9.0])
"""The target's (constant) velocity relative to the solar-system barycentre in the SPK, km/s (light-time tests)."""
PIXEL_MM = 0.0078125
"""IK pixel pitch (7.8125 µm = 2⁻⁷ mm, exact in binary, so focal/pitch gives fx to the bit)."""

LSK = """KPL/LSK
\\begindata
DELTET/DELTA_T_A = 32.184
DELTET/K = 1.657D-3
DELTET/EB = 1.671D-2
DELTET/M = ( 6.239996D0 1.99096871D-7 )
DELTET/DELTA_AT = ( 10, @1972-JAN-1 11, @1972-JUL-1 12, @1973-JAN-1 13, @1974-JAN-1 14, @1975-JAN-1
                    15, @1976-JAN-1 16, @1977-JAN-1 17, @1978-JAN-1 18, @1979-JAN-1 19, @1980-JAN-1
                    20, @1981-JUL-1 21, @1982-JUL-1 22, @1983-JUL-1 23, @1985-JUL-1 24, @1988-JAN-1
                    25, @1990-JAN-1 26, @1991-JAN-1 27, @1992-JUL-1 28, @1993-JUL-1 29, @1994-JUL-1
                    30, @1996-JAN-1 31, @1997-JUL-1 32, @1999-JAN-1 33, @2006-JAN-1 34, @2009-JAN-1
                    35, @2012-JUL-1 36, @2015-JUL-1 37, @2017-JAN-1 )
\\begintext
"""

SCLK = f"""KPL/SCLK
\\begindata
SCLK_KERNEL_ID = ( @2000-01-01/00:00 )
SCLK_DATA_TYPE_{-SC_ID} = ( 1 )
SCLK01_TIME_SYSTEM_{-SC_ID} = ( 1 )
SCLK01_N_FIELDS_{-SC_ID} = ( 2 )
SCLK01_MODULI_{-SC_ID} = ( 4294967296 65536 )
SCLK01_OFFSETS_{-SC_ID} = ( 0 0 )
SCLK01_OUTPUT_DELIM_{-SC_ID} = ( 1 )
SCLK_PARTITION_START_{-SC_ID} = ( 0.0 )
SCLK_PARTITION_END_{-SC_ID} = ( 2.8147497671065E+14 )
SCLK01_COEFFICIENTS_{-SC_ID} = ( 0.0 0.0 1.0 )
\\begintext
"""
"""Spacecraft clock: ticks of 1/65536 s counted from the J2000 epoch (TDB)."""


def _fk() -> str:
    a1, a2, a3 = CAM_FROM_BUS_DEG
    return f"""KPL/FK
\\begindata
NAIF_BODY_NAME += ( '{SC_NAME}' )
NAIF_BODY_CODE += ( {SC_ID} )
FRAME_{BUS_FRAME} = {BUS_ID}
FRAME_{BUS_ID}_NAME = '{BUS_FRAME}'
FRAME_{BUS_ID}_CLASS = 3
FRAME_{BUS_ID}_CLASS_ID = {BUS_ID}
FRAME_{BUS_ID}_CENTER = {SC_ID}
CK_{BUS_ID}_SCLK = {SC_ID}
CK_{BUS_ID}_SPK = {SC_ID}
FRAME_{CAM_FRAME} = {CAM_ID}
FRAME_{CAM_ID}_NAME = '{CAM_FRAME}'
FRAME_{CAM_ID}_CLASS = 4
FRAME_{CAM_ID}_CLASS_ID = {CAM_ID}
FRAME_{CAM_ID}_CENTER = {SC_ID}
TKFRAME_{CAM_ID}_RELATIVE = '{BUS_FRAME}'
TKFRAME_{CAM_ID}_SPEC = 'ANGLES'
TKFRAME_{CAM_ID}_UNITS = 'DEGREES'
TKFRAME_{CAM_ID}_AXES = ( 1 2 3 )
TKFRAME_{CAM_ID}_ANGLES = ( {a1!r} {a2!r} {a3!r} )
\\begintext
"""


def _ik(p: Pass) -> str:
    c = p.frames[0].camera
    return f"""KPL/IK
\\begindata
INS{CAM_ID}_FOCAL_LENGTH = ( {c.fx * PIXEL_MM!r} )
INS{CAM_ID}_PIXEL_SIZE = ( {PIXEL_MM * 1000.0!r} )
INS{CAM_ID}_PIXEL_SAMPLES = ( {c.width} )
INS{CAM_ID}_PIXEL_LINES = ( {c.height} )
INS{CAM_ID}_FOV_CENTER_PIXEL = ( {c.cx!r} {c.cy!r} )
\\begintext
"""


def _pck(p: Pass, naif: int, et0: float) -> str:
    """Radii, GM and the simulator's pole model as an IAU rotation model (α₀, δ₀ fixed; W = W₀ + Ẇ d)."""
    body, pole = p.scenario.body, p.scenario.pole
    rate_deg_day = float(np.degrees(pole.spin_rate_radps) * 86400.0)
    w0 = float(np.degrees(pole.prime_meridian_rad - pole.spin_rate_radps * et0))  # W at the J2000 epoch
    ra, dec = float(np.degrees(pole.pole_ra_rad)), float(np.degrees(pole.pole_dec_rad))
    r = [x / 1e3 for x in body.radii_m]
    return f"""KPL/PCK
\\begindata
BODY{naif}_RADII = ( {r[0]!r} {r[1]!r} {r[2]!r} )
BODY{naif}_GM = ( {body.gm / 1e9!r} )
BODY{naif}_POLE_RA = ( {ra!r} 0.0 0.0 )
BODY{naif}_POLE_DEC = ( {dec!r} 0.0 0.0 )
BODY{naif}_PM = ( {w0!r} {rate_deg_day!r} 0.0 )
\\begintext
"""


@dataclass(frozen=True)
class Kernels:
    meta: Path
    frames_csv: Path
    files: dict[str, Path]


def et_of(t_ns: int) -> float:
    """ET of a frame time through SPICE's own UTC parser (nanosecond string), independent of the ingest code."""
    return sp.str2et(str(np.datetime64(int(t_ns), "ns")))


def write_kernels(p: Pass, folder: Path, *, target: str = "MARS", naif: int = 499) -> Kernels:
    """Kernels of the pass in ``folder`` and a meta-kernel loading them, plus the frame list (image, t_ns)."""
    folder.mkdir(parents=True, exist_ok=True)
    files = {name: folder / name for name in ("naif.tls", "sim.tsc", "sim.tf", "sim.ti", "sim.tpc", "sim.bsp", "sim.bc")}
    files["naif.tls"].write_text(LSK, encoding="ascii")
    files["sim.tsc"].write_text(SCLK, encoding="ascii")
    files["sim.tf"].write_text(_fk(), encoding="ascii")
    files["sim.ti"].write_text(_ik(p), encoding="ascii")
    sp.reset()
    sp.furnsh([str(files[k]) for k in ("naif.tls", "sim.tsc", "sim.tf")])
    try:
        et = np.array([et_of(f.t_ns) for f in p.frames])
        et0 = et_of(p.scenario.time.start_ns)
        files["sim.tpc"].write_text(_pck(p, naif, et0), encoding="ascii")
        states = np.array([np.concatenate([f.truth.position_m, f.truth.velocity_mps]) for f in p.frames]) / 1e3
        sun = np.array([np.concatenate([f.sun_dir_inertial * f.sun_distance_m, np.zeros(3)]) for f in p.frames]) / 1e3
        handle = sp.spkopn(str(files["sim.bsp"]), "opnav sim", 0)
        pad = 10.0  # s of straight-line states either side: SPICE's stellar aberration differentiates the observer's state
        first = np.concatenate([states[0, :3] - pad * states[0, 3:], states[0, 3:]])
        last = np.concatenate([states[-1, :3] + pad * states[-1, 3:], states[-1, 3:]])
        sc_et = np.concatenate([[et[0] - pad], et, [et[-1] + pad]])
        sp.spkw13(handle, SC_ID, naif, "J2000", sc_et[0], sc_et[-1], "spacecraft", 3, len(sc_et),
                  np.vstack([first, states, last]), sc_et)
        epochs = np.concatenate([[et[0] - 3600.0], et, [et[-1] + 3600.0]])  # beyond the light times (to the Sun, 13 min)
        sp.spkw13(handle, 10, naif, "J2000", epochs[0], epochs[-1], "sun", 3, len(epochs),
                  np.vstack([sun[:1], sun, sun[-1:]]), epochs)
        heliocentric = -sun[0, :3] + np.outer(epochs - et[0], TARGET_VELOCITY_KMS)
        target = np.hstack([heliocentric, np.tile(TARGET_VELOCITY_KMS, (len(epochs), 1))])
        sp.spkw13(handle, naif, 0, "J2000", epochs[0], epochs[-1], "target", 3, len(epochs), target, epochs)
        sp.spkcls(handle)
        cam_from_bus = sp.pxform(BUS_FRAME, CAM_FRAME, et[0])  # the FK's fixed rotation, as SPICE reads it
        sclk = np.array([sp.sce2c(SC_ID, t) for t in et])
        quats = []
        for f in p.frames:
            cam_from_inertial = Rotation.from_quat(f.truth.q_inertial_from_cam).inv().as_matrix()
            quats.append(sp.m2q(cam_from_bus.T @ cam_from_inertial))  # C-matrix: bus from J2000
        handle = sp.ckopn(str(files["sim.bc"]), "opnav sim", 0)
        sp.ckw03(handle, sclk[0], sclk[-1], BUS_ID, "J2000", False, "bus", len(sclk), sclk, np.array(quats),
                 np.zeros((len(sclk), 3)), 1, [sclk[0]])
        sp.ckcls(handle)
    finally:
        sp.reset()
    meta = folder / "sim.tm"
    names = " ".join(f"'$K/{path.name}'" for path in files.values())
    meta.write_text(f"KPL/MK\n\\begindata\nPATH_VALUES = ( '{folder}' )\nPATH_SYMBOLS = ( 'K' )\n"
                    f"KERNELS_TO_LOAD = ( {names} )\n\\begintext\n", encoding="ascii")
    frames_csv = p.folder / "frames.csv"
    frames_csv.write_text("image,t_ns,exposure_s\n" + "".join(
        f"{name},{f.t_ns},{f.exposure_s!r}\n" for name, f in zip(p.images, p.frames)), encoding="ascii")
    return Kernels(meta, frames_csv, files)
