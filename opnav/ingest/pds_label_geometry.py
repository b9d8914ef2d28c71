"""Observation geometry stated in a PDS3 or PDS4 label (the camera's position, velocity and attitude, the Sun).

PDS3 keywords (values as ``pdr`` parses them; units from the label's ``<...>``, else the default shown):

- ``SC_TARGET_POSITION_VECTOR`` (km) — spacecraft → target centre; required of a geometry label;
- ``SC_SUN_POSITION_VECTOR`` (km) — spacecraft → Sun; required;
- ``SC_TARGET_VELOCITY_VECTOR`` (km/s) — target relative to the spacecraft; optional;
- ``TARGET_CENTER_DISTANCE`` (km) — optional; must agree with the position vector to 0.1 %;
- the pointing, required, as ``QUATERNION`` = (q0, q1, q2, q3), scalar first, rotating J2000 vectors into the
  camera frame (the SPICE C-matrix convention), and/or ``RIGHT_ASCENSION``/``DECLINATION``/``TWIST_ANGLE``
  (deg) of the boresight with C = [TWIST]₃ [90° − DEC]₁ [RA + 90°]₃ (SPICE's RA/DEC/twist Euler form); when
  both are given they must agree to 1 mrad.

The vectors are taken in EME J2000 at ``START_TIME``, as the PDS3 labels that carry them state (a
``COORDINATE_SYSTEM_NAME`` other than J2000 is refused).  Sources: the Rosetta SESAME PDS3 label NOTE
("SC_SUN_POSITION_VECTOR, SC_TARGET_POSITION_VECTOR and SC_TARGET_VELOCITY_VECTOR are related to the equatorial
J2000 inertial frame ... computed for the time = START_TIME"; archives.esac.esa.int/psa, RL-E-SESAME-3-EAR3-V1.0),
the Cassini UVIS geometry README ("All geometry values in the label are computed at the time given by the
START_TIME keyword"; atmos.nmsu.edu/PDS/data/couvis_0007/SOFTWARE/GEOM/GEOM_README.TXT) and the New Horizons
quaternion description (pdssbn.astro.umd.edu/holdings/nh-x-swap-3-launch-v1.0/document/quat_axyz_j2k_to_instr.asc).

PDS4 classes of the Geometry discipline dictionary (``geom:``, matched by local name, units from ``unit=``;
pds.nasa.gov/datastandards/dictionaries, ldd-geom user guide; example: New Horizons MVIC labels):

- ``Vector_Cartesian_Position_Spacecraft_To_Target`` (``x|y|z_position``) — required;
- ``Vector_Cartesian_Position_Sun_To_Target`` — required (the Sun direction);
- ``Vector_Cartesian_Velocity_Spacecraft_Relative_To_Target`` (``x|y|z_velocity``) — optional;
- ``spacecraft_target_center_distance`` — optional, checked as in PDS3;
- ``Quaternion_Plus_To_From`` (``qcos``, ``qsin1..3``) rotating vectors from its ``Rotate_From`` frame into its
  ``Rotate_To`` frame, one of which must be J2000 (``name`` or ``frame_spice_name``) — required;
- the time: ``geometry_reference_time_utc``, else ``start_date_time``.

Vectors are taken in J2000; a ``Reference_Frame_Identification``/``Coordinate_System_Identification`` naming
another frame is refused.  The camera frame the pointing gives is taken as this project's (+z boresight, +x along
columns, +y along rows of the displayed image).  A label with none of these keywords has no label geometry; one with
some but not all, or with values that contradict each other, is refused naming the file and the keyword.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from opnav.ingest.common import IngestError, utc_to_ns

F64 = NDArray[np.float64]
J2000_NAMES = {"J2000", "EME J2000", "EMEJ2000", "EME2000", "EME_J2000", "ICRF", "EARTH MEAN EQUATOR J2000"}
LENGTH_M = {"KM": 1e3, "M": 1.0}
SPEED_MPS = {"KM/S": 1e3, "KM/SEC": 1e3, "M/S": 1.0, "M/SEC": 1.0}
ANGLE_RAD = {"DEG": np.pi / 180, "DEGREES": np.pi / 180, "RAD": 1.0}
DISTANCE_RTOL = 1e-3
POINTING_TOL_RAD = 1e-3
PDS3_KEYS = ("SC_TARGET_POSITION_VECTOR", "SC_SUN_POSITION_VECTOR", "SC_TARGET_VELOCITY_VECTOR", "TARGET_CENTER_DISTANCE",
             "QUATERNION", "RIGHT_ASCENSION", "DECLINATION", "TWIST_ANGLE")
PDS4_CLASSES = ("Vector_Cartesian_Position_Spacecraft_To_Target", "Vector_Cartesian_Position_Sun_To_Target",
                "Vector_Cartesian_Velocity_Spacecraft_Relative_To_Target", "Quaternion_Plus_To_From")


@dataclass(frozen=True)
class LabelGeometry:
    """The label's geometry at ``t_ref_ns`` (J2000, SI): camera relative to the target, target → Sun, attitude."""

    t_ref_ns: int
    position_m: F64
    sun_from_target_m: F64
    velocity_mps: F64 | None
    q_inertial_from_cam: F64
    keywords: str

    def position_at(self, t_ns: int) -> F64:
        """The camera's position at ``t_ns``, propagated linearly with the velocity when the label gives one."""
        if self.velocity_mps is None:
            return self.position_m
        return self.position_m + self.velocity_mps * ((t_ns - self.t_ref_ns) * 1e-9)


def _scaled(value: Any, units: dict[str, float], default: str, where: str) -> F64:
    """A PDS3 scalar or tuple (``{value, units}`` items) in SI."""
    items = value if isinstance(value, (tuple, list)) else (value,)
    names = {str(v["units"]).upper() for v in items if isinstance(v, dict)}
    if len(names) > 1:
        raise IngestError(f"{where}: mixed units {sorted(names)}")
    name = names.pop() if names else default
    if name not in units:
        raise IngestError(f"{where}: unit <{name}> is not one of {', '.join(units)}")
    try:
        numbers = np.array([float(v["value"] if isinstance(v, dict) else v) for v in items])
    except (TypeError, ValueError):
        raise IngestError(f"{where}: {value!r} is not a number or tuple of numbers") from None
    if not np.isfinite(numbers).all():
        raise IngestError(f"{where}: {value!r} is not finite")
    return numbers * units[name]


def _vector(value: Any, units: dict[str, float], default: str, where: str) -> F64:
    v = _scaled(value, units, default, where)
    if v.shape != (3,):
        raise IngestError(f"{where}: expected 3 components, got {v.size}")
    return v


def _unit_quat(q_scalar_first: F64, where: str) -> F64:
    norm = float(np.linalg.norm(q_scalar_first))
    if not abs(norm - 1.0) < 1e-6:
        raise IngestError(f"{where}: quaternion norm {norm:.9g} is not 1")
    return q_scalar_first / norm


def _cam_from_j2000_quat(q: F64) -> Rotation:
    """SPICE quaternion (scalar first) of the C-matrix J2000 → camera as a rotation."""
    return Rotation.from_quat([q[1], q[2], q[3], q[0]])


def _check_distance(position_m: F64, distance_m: float | None, where: str) -> None:
    r = float(np.linalg.norm(position_m))
    if distance_m is not None and abs(distance_m - r) > DISTANCE_RTOL * r:
        raise IngestError(f"{where} = {distance_m / 1e3:.6g} km contradicts |SC_TARGET_POSITION_VECTOR| = {r / 1e3:.6g} km")


def _partial(path: Path, present: list[str], missing: list[str]) -> IngestError:
    return IngestError(f"{path}: label geometry is partial: it has {', '.join(present)} but no {' or '.join(missing)} "
                       "(give all of them, or none to take the geometry from SPICE)")


def pds3_geometry(data: Any, path: Path) -> LabelGeometry | None:
    """The PDS3 label's geometry (module docstring), or None when it has none of its keywords."""
    raw = {key: data.metaget(key, None) for key in PDS3_KEYS}
    present = [key for key, value in raw.items() if value is not None]
    if not present:
        return None
    system = data.metaget("COORDINATE_SYSTEM_NAME", None)
    if system is not None and str(system).upper() not in J2000_NAMES:
        raise IngestError(f"{path}: COORDINATE_SYSTEM_NAME = {system!r}; label geometry is read only in J2000")
    angles = [raw[k] is not None for k in ("RIGHT_ASCENSION", "DECLINATION", "TWIST_ANGLE")]
    if any(angles) and not all(angles):
        missing = [k for k, a in zip(("RIGHT_ASCENSION", "DECLINATION", "TWIST_ANGLE"), angles) if not a]
        raise _partial(path, [k for k in present if k in ("RIGHT_ASCENSION", "DECLINATION", "TWIST_ANGLE")], missing)
    missing = [k for k in ("SC_TARGET_POSITION_VECTOR", "SC_SUN_POSITION_VECTOR") if raw[k] is None]
    if raw["QUATERNION"] is None and not all(angles):
        missing.append("QUATERNION (or RIGHT_ASCENSION/DECLINATION/TWIST_ANGLE)")
    if missing:
        raise _partial(path, present, missing)
    def at(key: str) -> str:
        return f"{path}: {key}"

    target = _vector(raw["SC_TARGET_POSITION_VECTOR"], LENGTH_M, "KM", at("SC_TARGET_POSITION_VECTOR"))
    sun = _vector(raw["SC_SUN_POSITION_VECTOR"], LENGTH_M, "KM", at("SC_SUN_POSITION_VECTOR"))
    velocity = None
    if raw["SC_TARGET_VELOCITY_VECTOR"] is not None:
        velocity = -_vector(raw["SC_TARGET_VELOCITY_VECTOR"], SPEED_MPS, "KM/S", at("SC_TARGET_VELOCITY_VECTOR"))
    if raw["TARGET_CENTER_DISTANCE"] is not None:
        distance = float(_scaled(raw["TARGET_CENTER_DISTANCE"], LENGTH_M, "KM", at("TARGET_CENTER_DISTANCE"))[0])
        _check_distance(target, distance, at("TARGET_CENTER_DISTANCE"))
    cam_from_j2000 = None
    if raw["QUATERNION"] is not None:
        q = _scaled(raw["QUATERNION"], {"N/A": 1.0}, "N/A", at("QUATERNION"))
        if q.shape != (4,):
            raise IngestError(f"{at('QUATERNION')}: expected 4 components (q0, q1, q2, q3), got {q.size}")
        cam_from_j2000 = _cam_from_j2000_quat(_unit_quat(q, at("QUATERNION")))
    if all(angles):
        ra, dec, twist = (float(_scaled(raw[k], ANGLE_RAD, "DEG", at(k))[0]) for k in ("RIGHT_ASCENSION", "DECLINATION", "TWIST_ANGLE"))
        from_angles = Rotation.from_euler("ZXZ", [ra + np.pi / 2, np.pi / 2 - dec, twist]).inv()
        if cam_from_j2000 is not None:
            angle = float((from_angles * cam_from_j2000.inv()).magnitude())
            if angle > POINTING_TOL_RAD:
                raise IngestError(f"{path}: QUATERNION and RIGHT_ASCENSION/DECLINATION/TWIST_ANGLE disagree by "
                                  f"{angle * 1e3:.3g} mrad (> {POINTING_TOL_RAD * 1e3:g})")
        if cam_from_j2000 is None:
            cam_from_j2000 = from_angles
    start = data.metaget("START_TIME", None)
    if start is None:
        raise IngestError(f"{path}: the label has geometry but no START_TIME (its reference time)")
    return LabelGeometry(t_ref_ns=utc_to_ns(str(start), where=at("START_TIME")), position_m=-target,
                         sun_from_target_m=sun - target, velocity_mps=velocity,
                         q_inertial_from_cam=cam_from_j2000.inv().as_quat(), keywords="PDS3 label geometry keywords")


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _find(root: ET.Element, name: str) -> list[ET.Element]:
    return [e for e in root.iter() if _local(e.tag) == name]


def _child_text(element: ET.Element, name: str) -> str | None:
    for e in element.iter():
        if _local(e.tag) == name and e.text is not None and e.text.strip():
            return e.text.strip()
    return None


def _pds4_vector(element: ET.Element, kind: str, units: dict[str, float], where: str) -> F64:
    out = []
    for axis in "xyz":
        e = next((c for c in element if _local(c.tag) == f"{axis}_{kind}"), None)
        if e is None or e.text is None:
            raise IngestError(f"{where}: no {axis}_{kind}")
        unit = str(e.get("unit", "")).upper()
        if unit not in units:
            raise IngestError(f"{where}/{axis}_{kind}: unit {unit!r} is not one of {', '.join(units)}")
        out.append(_scaled(e.text.strip(), units, unit, f"{where}/{axis}_{kind}")[0])
    return np.array(out)


def _frame_names(element: ET.Element) -> set[str]:
    return {(e.text or "").strip().upper() for e in element.iter() if _local(e.tag) in ("name", "frame_spice_name")}


def pds4_geometry(path: Path, default_t_ns: int) -> LabelGeometry | None:
    """The PDS4 label's ``geom:`` geometry (module docstring), or None when it has none of its classes."""
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise IngestError(f"{path}: the PDS4 label is not readable XML ({exc})") from None
    found = {name: _find(root, name) for name in PDS4_CLASSES}
    present = [name for name, hits in found.items() if hits]
    if not present:
        return None
    for name in ("Reference_Frame_Identification", "Coordinate_System_Identification"):
        for e in _find(root, name):
            names = _frame_names(e) - {""}
            if names and not names & J2000_NAMES:
                raise IngestError(f"{path}: {name} names {sorted(names)}; label geometry is read only in J2000")
    missing = [n for n in (PDS4_CLASSES[0], PDS4_CLASSES[1], PDS4_CLASSES[3]) if not found[n]]
    if missing:
        raise _partial(path, present, missing)
    for name, hits in found.items():
        if len(hits) > 1:
            raise IngestError(f"{path}: {name} appears {len(hits)} times; which one applies is ambiguous")
    def at(key: str) -> str:
        return f"{path}: {key}"

    target = _pds4_vector(found[PDS4_CLASSES[0]][0], "position", LENGTH_M, at(PDS4_CLASSES[0]))
    sun_to_target = _pds4_vector(found[PDS4_CLASSES[1]][0], "position", LENGTH_M, at(PDS4_CLASSES[1]))
    velocity = None
    if found[PDS4_CLASSES[2]]:
        velocity = _pds4_vector(found[PDS4_CLASSES[2]][0], "velocity", SPEED_MPS, at(PDS4_CLASSES[2]))
    distance = _find(root, "spacecraft_target_center_distance")
    if distance:
        e = distance[0]
        unit = str(e.get("unit", "")).upper()
        _check_distance(target, float(_scaled(e.text, LENGTH_M, unit, at("spacecraft_target_center_distance"))[0]),
                        at("spacecraft_target_center_distance"))
    quat = found[PDS4_CLASSES[3]][0]
    where = at(PDS4_CLASSES[3])
    try:
        q = np.array([float(_child_text(quat, k)) for k in ("qcos", "qsin1", "qsin2", "qsin3")])
    except (TypeError, ValueError):
        raise IngestError(f"{where}: qcos, qsin1, qsin2 and qsin3 must all be numbers") from None
    rotation = Rotation.from_quat(_unit_quat(q, where)[[1, 2, 3, 0]])  # vectors Rotate_From → Rotate_To
    frm, to = (next((e for e in quat if _local(e.tag) == n), None) for n in ("Rotate_From", "Rotate_To"))
    frm_j2000 = frm is not None and bool(_frame_names(frm) & J2000_NAMES)
    to_j2000 = to is not None and bool(_frame_names(to) & J2000_NAMES)
    if frm_j2000 == to_j2000:
        raise IngestError(f"{where}: exactly one of Rotate_From/Rotate_To must name J2000 (the other is the camera)")
    inertial_from_cam = rotation if to_j2000 else rotation.inv()
    t_ref = _child_text(root, "geometry_reference_time_utc")
    t_ref_ns = default_t_ns if t_ref is None else utc_to_ns(t_ref, where=at("geometry_reference_time_utc"))
    return LabelGeometry(t_ref_ns=t_ref_ns, position_m=-target, sun_from_target_m=-sun_to_target, velocity_mps=velocity,
                         q_inertial_from_cam=inertial_from_cam.as_quat(), keywords="PDS4 geom: label classes")
