"""The dataset's saturation level (``opnav.extra saturation_dn``): written by the simulator from its sensor, through the
file and back, from the embedded scenario TOML for datasets without the field, written by ingest, refused malformed."""

import dataclasses
import warnings

import pytest
from replay_fixtures import make_dataset, small_scenario_text

from opnav.bodies import get_body
from opnav.ingest.common import ingest_info
from opnav.mcap_format import DatasetReader
from opnav.mcap_format.reader import saturation_dn
from opnav.mcap_format.schemas import SCENARIO_TOML_KEY
from opnav.sim.scenario import parse_scenario
from opnav.sim.simulator import dataset_info


def test_the_simulator_writes_the_sensor_s_level_and_the_file_gives_it_back(tmp_path):
    text = small_scenario_text(1, width=64, fx=440.0)
    assert dataset_info(parse_scenario(text, source="s")).extra["saturation_dn"] == "3850.0"  # 30,000 e⁻ / 8 + 100 < 4095
    adc = text.replace("gain_e_per_dn = 8.0", "gain_e_per_dn = 2.0")  # full well 15,100 DN: the 12-bit ADC clips first
    assert dataset_info(parse_scenario(adc, source="s")).extra["saturation_dn"] == "4095.0"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        info = DatasetReader(make_dataset(tmp_path / "ds.mcap", 1, text=text)).info
    assert saturation_dn(info) == 3850.0
    old = dataclasses.replace(info, extra={k: v for k, v in info.extra.items() if k != "saturation_dn"})
    assert saturation_dn(old) == 3850.0  # a dataset written before the field: from its embedded scenario's sensor
    assert saturation_dn(dataclasses.replace(old, extra={})) is None  # unknown: the extraction detects it


def test_ingest_states_the_level_and_a_malformed_one_is_refused_naming_the_key():
    info = ingest_info(get_body("Moon"), source="table", name="x", truth_source="t", saturation_dn=4000.0)
    assert info.extra["saturation_dn"] == "4000.0" and saturation_dn(info) == 4000.0
    for bad in ("x", "-1", "nan"):
        with pytest.raises(ValueError, match=f"opnav.extra saturation_dn = '{bad}'"):
            saturation_dn(dataclasses.replace(info, extra={"saturation_dn": bad, SCENARIO_TOML_KEY: ""}))
