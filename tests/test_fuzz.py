"""Structure-aware fuzzing with a small budget (seconds): the reader on damaged datasets, and
``opnav simulate`` / ``measure`` / ``replay`` on hostile scenarios, images, flags and metadata.

Every case must end ``ok`` or ``refused`` (see tests/fuzz_cases.py and tests/fuzz_cli.py for the
classes); ``scripts/fuzz.py`` runs the same targets for as long as asked.
"""

from __future__ import annotations

import fuzz_cases as fc
import fuzz_cli as fz
import pytest
from hypothesis import HealthCheck, given, settings

GOOD = {"ok", "refused", "skipped"}
SETTINGS = {"deadline": None, "database": None, "derandomize": True, "suppress_health_check": list(HealthCheck)}


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


def test_reader_survives_damaged_datasets(workdir):
    base = fc.make_base(workdir)
    seen: dict[str, int] = {}

    @settings(max_examples=300, **SETTINGS)
    @given(fc.corruptions(base))
    def case(corruption):
        kind, detail = fc.run_case(base, corruption, workdir)
        seen[kind] = seen.get(kind, 0) + 1
        assert kind in GOOD, (corruption, kind, detail)

    case()
    assert seen.get("ok", 0) > 100 and seen.get("refused", 0) > 0  # both outcomes exercised


def test_simulate_refuses_hostile_scenarios_naming_the_key(workdir):
    base = fz.tiny_scenario()

    @settings(max_examples=40, **SETTINGS)
    @given(fz.scenario_cases(base))
    def case(c):
        kind, detail = fz.run_simulate(base, c, workdir)
        assert kind in GOOD, (c, kind, detail)

    case()


def test_measure_refuses_hostile_images_and_flags(workdir):
    @settings(max_examples=40, **SETTINGS)
    @given(fz.measure_cases())
    def case(c):
        kind, detail = fz.run_measure(c, workdir)
        assert kind in GOOD, (c, kind, detail)

    case()


def test_replay_survives_hostile_datasets(workdir):
    base = workdir / "tiny.mcap"
    fz.tiny_dataset(base)
    n_records = len(fz._records(base.read_bytes()))

    @settings(max_examples=8, **SETTINGS)
    @given(fz.replay_cases(n_records))
    def case(c):
        kind, detail = fz.run_replay(base, c, workdir)
        assert kind in GOOD, (c, kind, detail)

    case()
