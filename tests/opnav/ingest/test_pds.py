"""PDS3 products (detached labels + raw images, written by the test from a simulated pass) with SPICE geometry:
the same frames as the simulator's, whatever the label's display direction and time format."""

from __future__ import annotations

import numpy as np
import pytest
from ingest_fixtures import simulated_pass, write_pds3
from scipy.spatial.transform import Rotation
from spice_fixtures import CAM_FRAME, SC_NAME, write_kernels

from opnav.ingest import IngestError, SpiceOptions, pds_frames


@pytest.fixture(scope="module")
def kernels(tmp_path_factory):
    p = simulated_pass(tmp_path_factory.mktemp("pass"))
    return p, write_kernels(p, p.folder / "kernels")


def _options(k, **kw):
    return SpiceOptions(kernels=k.meta, observer=SC_NAME, target="MARS", camera_frame=CAM_FRAME, abcorr="NONE", **kw)


def test_pds3_products_with_kernels_give_the_simulated_frames(kernels, tmp_path):
    p, k = kernels
    labels = [write_pds3(f, tmp_path, f"img{f.index}", upward=f.index % 2 == 1, doy=f.index == 2) for f in p.frames]
    info, frames = pds_frames(labels, _options(k))
    frames = list(frames)
    assert info.generator.startswith("opnav ingest pds") and info.extra["truth.kind"] == "reconstructed reference"
    for got, want in zip(frames, p.frames):
        assert got.t_ns == want.t_ns and got.exposure_s == pytest.approx(want.exposure_s, rel=1e-12)
        np.testing.assert_array_equal(got.image, want.image)
        assert np.linalg.norm(got.truth.position_m - want.truth.position_m) < 1e-3
        angle = (Rotation.from_quat(got.q_inertial_from_cam).inv() * Rotation.from_quat(want.truth.q_inertial_from_cam)).magnitude()
        assert angle < 1e-9


def test_label_without_start_time_is_named(kernels, tmp_path):
    p, k = kernels
    label = write_pds3(p.frames[0], tmp_path, "nostart", upward=False, doy=False)
    label.write_text("\r\n".join(line for line in label.read_text(encoding="ascii").splitlines()
                                 if not line.startswith("START_TIME")), encoding="ascii")
    _, frames = pds_frames([label], _options(k))
    with pytest.raises(IngestError, match="nostart.lbl: the label has no START_TIME"):
        next(frames)
