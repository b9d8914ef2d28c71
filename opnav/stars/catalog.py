"""The reference star catalogue of a dataset.

A simulated dataset embeds its scenario TOML (``DatasetInfo.extra["scenario_toml"]``); its
``[stars]`` table (``count``, ``mag_min``, ``mag_max``, ``seed``, default the scenario seed) names
the seeded synthetic sky the simulator drew (``opnav.sim.starfield.random_catalog``, eq. 2 there), so
the catalogue is regenerated bit for bit from it.  A dataset without that table has no catalogue
here (a real catalogue file can be added as a second source later).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from opnav.frame import DatasetInfo
from opnav.mcap_format.schemas import SCENARIO_TOML_KEY
from opnav.sim.scenario import ScenarioError, parse_scenario
from opnav.sim.starfield import random_catalog

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class StarCatalog:
    """Catalogue stars: inertial unit directions (N, 3) (ICRF axes), V magnitudes (N,), and where they came from."""

    dir_inertial: F64
    magnitude: F64
    source: str


def _documented_catalog(extra: dict[str, str], name: str) -> StarCatalog:
    """The catalogue the card v1.1 fields ``stars.*`` of ``opnav.extra`` describe (ValueError naming the key)."""
    kind = extra["stars.catalogue"]
    if kind != "synthetic":
        raise ValueError(f"dataset {name!r}: opnav.extra stars.catalogue = {kind!r}; this reader knows 'synthetic'")

    def value(key: str, cast: type, lo: float, hi: float) -> float:
        raw = extra.get(f"stars.{key}")
        try:
            x = cast(raw)
        except (TypeError, ValueError):
            raise ValueError(f"dataset {name!r}: opnav.extra stars.{key} = {raw!r} is not a {cast.__name__}") from None
        if not (np.isfinite(x) and lo <= x <= hi):
            raise ValueError(f"dataset {name!r}: opnav.extra stars.{key} = {raw!r} must be in [{lo:g}, {hi:g}]")
        return x

    count, seed = value("count", int, 1, 1_000_000), value("seed", int, 0, 2**63 - 1)
    mag_min, mag_max = value("mag_min", float, -30, 30), value("mag_max", float, -30, 30)
    if mag_max <= mag_min:
        raise ValueError(f"dataset {name!r}: opnav.extra stars.mag_max = {mag_max:g} must exceed stars.mag_min = {mag_min:g}")
    dirs, mags = random_catalog(count, seed=seed, mag_min=mag_min, mag_max=mag_max)
    return StarCatalog(dirs, mags, f"{name}: synthetic catalogue, {count} stars, V {mag_min:g}…{mag_max:g}, seed {seed}")


def dataset_catalog(info: DatasetInfo) -> StarCatalog:
    """The star catalogue of a dataset: from the card's ``stars.*`` fields of ``opnav.extra`` (v1.1),
    else from the ``[stars]`` table of its embedded scenario (v1 files).

    Parameters
    ----------
    info : DatasetInfo
        With ``extra["scenario_toml"]`` (simulated datasets carry it).

    Returns
    -------
    StarCatalog
        The catalogue the simulator rendered, ``random_catalog(count, seed, mag_min, mag_max)``.

    Raises
    ------
    ValueError
        If the dataset embeds no scenario, the scenario does not parse, or its stars are disabled or
        zero in number (the message names the dataset and what is missing).
    """
    name = info.scenario or info.body or "dataset"
    if "stars.catalogue" in info.extra:
        return _documented_catalog(info.extra, name)
    text = info.extra.get(SCENARIO_TOML_KEY, "")
    if not text:
        raise ValueError(
            f"dataset {name!r} has no star catalogue: its metadata has no {SCENARIO_TOML_KEY!r} "
            "(only simulated datasets embed the scenario whose [stars] table defines the sky)"
        )
    try:
        scenario = parse_scenario(text, source=f"{name} (embedded scenario)")
    except ScenarioError as exc:
        raise ValueError(f"dataset {name!r} has no usable star catalogue: {exc}") from None
    stars = scenario.stars
    if not stars.enabled or stars.count == 0:
        raise ValueError(
            f"dataset {name!r} has no star catalogue: its scenario's [stars] table is "
            f"{'disabled' if not stars.enabled else 'empty (count = 0)'}"
        )
    seed = scenario.seed if stars.seed is None else stars.seed
    dirs, mags = random_catalog(stars.count, seed=seed, mag_min=stars.mag_min, mag_max=stars.mag_max)
    source = f"{name}: synthetic catalogue, {stars.count} stars, V {stars.mag_min:g}…{stars.mag_max:g}, seed {seed}"
    return StarCatalog(dirs, mags, source)
