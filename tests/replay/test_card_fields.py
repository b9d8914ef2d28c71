"""Card v1.1 documented fields of opnav.extra: written by the simulator, read by replay (star catalogue,
attitude σ) without the embedded scenario TOML, and refused naming the key when malformed."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from replay_fixtures import small_scenario_text

from opnav.mcap_format.schemas import SCENARIO_TOML_KEY
from opnav.sim.scenario import parse_scenario
from opnav.sim.simulator import dataset_info
from opnav.stars.catalog import dataset_catalog
from replay.stages import attitude_sigma


@pytest.fixture(scope="module")
def info():
    return dataset_info(parse_scenario(small_scenario_text(3, width=64, fx=440.0), source="small"))


def test_simulator_writes_the_documented_fields(info):
    extra = info.extra
    assert extra["n_frames"] == "3" and extra["stars.catalogue"] == "synthetic"
    assert extra["attitude_sigma_rad"] == "2e-05,2e-05,2e-05"
    assert float(extra["gain_e_per_dn"]) == 8.0 and float(extra["bias_dn"]) == 100.0


def test_catalogue_and_sigma_come_from_the_fields_alone(info):
    from_toml = dataset_catalog(dataclasses.replace(info, extra={SCENARIO_TOML_KEY: info.extra[SCENARIO_TOML_KEY]}))
    fields_only = dataclasses.replace(info, extra={k: v for k, v in info.extra.items() if k != SCENARIO_TOML_KEY})
    from_fields = dataset_catalog(fields_only)
    assert np.array_equal(from_fields.dir_inertial, from_toml.dir_inertial) and np.array_equal(from_fields.magnitude, from_toml.magnitude)
    assert attitude_sigma(fields_only) == (2e-5, 2e-5, 2e-5)


@pytest.mark.parametrize("key, value, message", [
    ("stars.count", "many", "opnav.extra stars.count = 'many' is not a int"),
    ("stars.mag_max", "-10", "stars.mag_max = -10 must exceed stars.mag_min"),
    ("stars.catalogue", "hipparcos", "stars.catalogue = 'hipparcos'"),
    ("attitude_sigma_rad", "x", "opnav.extra attitude_sigma_rad = 'x' is not a number"),
    ("attitude_sigma_rad", "0.5", "opnav.extra attitude_sigma_rad must be one number or three in [0, 0.1] rad"),
])
def test_malformed_fields_are_refused_naming_the_key(info, key, value, message):
    bad = dataclasses.replace(info, extra={**info.extra, key: value})
    with pytest.raises(ValueError) as err:
        dataset_catalog(bad) if key.startswith("stars.") else attitude_sigma(bad)
    assert message in str(err.value)
