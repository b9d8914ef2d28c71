"""Noise-free frames of this project's renderer for the photometric tests."""

from __future__ import annotations

import numpy as np

from opnav.sim.sensor import SensorConfig, apply_sensor

QUIET = SensorConfig(gain_e_per_dn=1.0, read_noise_e=0.0, shot_noise=False, bias_dn=100.0, bits=16, full_well_e=1e9,
                     quantum_efficiency=1.0)
"""A noise-free 16-bit sensor."""


def noise_free(sc):
    """The built scene ``sc``'s signal scaled to a 20,000 DN peak on :data:`QUIET`."""
    return apply_sensor(sc.signal_e * (20000.0 / sc.signal_e.max()), QUIET, np.random.default_rng(0))
