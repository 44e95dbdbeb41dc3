"""The scenario registry: one complete ``Scenario`` record per TR 36.777 scenario, named once in skylane.registry,
read by every channel function, the config's and RadioParams' choices, and the radio figures."""

import dataclasses
import math

import numpy as np
import pytest

from skylane import registry
from skylane.config import RadioConfig
from skylane.radio import (
    SCENARIO_NAMES,
    SCENARIOS,
    LawTerms,
    RadioParams,
    Scenario,
    altitude_range,
    channel,
    check_scenario,
    get_scenario,
    los_breakpoints,
    pathloss_coefficients,
    pathloss_los_db,
    pathloss_nlos_db,
    plots,
    shadowing_sigmas_db,
)


def _choices(section, name):
    return {f.name: f for f in dataclasses.fields(section)}[name].metadata["choices"]


def test_the_registry_the_records_and_the_choices_agree():
    assert tuple(SCENARIOS) == SCENARIO_NAMES == registry.SCENARIOS
    assert _choices(RadioConfig, "scenario") == registry.SCENARIOS
    assert _choices(RadioParams, "scenario") == registry.SCENARIOS
    assert RadioConfig().scenario in SCENARIOS and RadioParams().scenario in SCENARIOS


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_every_registered_scenario_has_a_complete_record(name):
    record = SCENARIOS[name]
    assert isinstance(record, Scenario) and record.name == name and record.title
    assert get_scenario(name) is record and check_scenario(name) == name
    for f in dataclasses.fields(Scenario):
        assert getattr(record, f.name) is not None, f.name
    for law in (record.d1_m, record.p1_m, record.los, record.nlos, record.sigma_los_db):
        assert callable(law)
    lo, hi = record.height_range_m
    assert altitude_range(name) == (lo, hi) and 0.0 <= lo < hi
    assert record.full_los_above_m > lo  # some height has a LoS probability below 1 somewhere
    assert isinstance(record.los_floored_by_fspl, bool) and isinstance(record.nlos_floored_by_los, bool)
    assert record.sigma_nlos_db > 0.0
    assert record.figure_heights_m and all(lo < h <= hi for h in record.figure_heights_m)

    # Every law evaluates to finite numbers of the right shape over the whole height range and a few carriers.
    h = np.linspace(lo, hi, 200)[1:]
    d1, p1 = los_breakpoints(name, h)
    partial = h <= record.full_los_above_m
    assert np.all(d1[partial] >= 18.0) and np.all(np.isfinite(d1[partial])) and np.all(p1 > 0.0)
    assert np.all(np.isinf(d1[~partial]))
    for fc in (0.7, 2.1, 28.0):
        coef = pathloss_coefficients(name, h, fc)
        for c in coef:
            assert c.shape == h.shape and np.all(np.isfinite(c))
        assert np.all(coef.los_b > 0.0) and np.all(coef.nlos_b > 0.0)  # loss grows with distance
        los = pathloss_los_db(name, 500.0, h, 25.0, fc)
        nlos = pathloss_nlos_db(name, 500.0, h, 25.0, fc)
        assert np.all(np.isfinite(los)) and np.all(np.isfinite(nlos)) and np.all(los > 0.0)
    sigmas = shadowing_sigmas_db(name, h)
    assert np.all(sigmas.los_db > 0.0) and np.all(sigmas.nlos_db == record.sigma_nlos_db)


def test_a_law_is_evaluated_on_the_shared_terms():
    # the records' laws are plain functions of LawTerms: UMa-AV LoS is 28 + 22 log d3D + 20 log fc
    t = LawTerms(np.array([100.0]), np.array([2.0]), np.array([6.0]), np.array([38.0]))
    a, b = SCENARIOS["uma-av"].los(t)
    assert (float(a[0]), float(b[0])) == (34.0, 22.0)


def test_an_unknown_scenario_names_the_choices():
    with pytest.raises(
        ValueError, match=r"unknown 3GPP TR 36.777 scenario 'dense'; choose one of \('uma-av'"
    ):
        get_scenario("dense")
    with pytest.raises(ValueError, match="unknown"):
        pathloss_coefficients("dense", 100.0, 2.1)


class _KeepFigures:
    """matplotlib.pyplot with ``close`` kept back, so that the drawn figures can be read."""

    def __init__(self, plt):
        self._plt = plt
        self.figures = []

    def __getattr__(self, name):
        return getattr(self._plt, name)

    def close(self, fig):
        self.figures.append(fig)


def test_the_figures_draw_one_panel_per_registered_scenario(tmp_path, monkeypatch):
    # a fourth record (UMa-AV's laws under another name) gets its own panel, with its title and heights
    extra = dataclasses.replace(
        SCENARIOS["uma-av"], name="test-av", title="Test-AV", figure_heights_m=(50.0,)
    )
    monkeypatch.setitem(channel.SCENARIOS, "test-av", extra)
    plt = plots._pyplot()
    keep = _KeepFigures(plt)
    plots._plot_pathloss(keep, tmp_path / "pl.png", RadioParams())
    plots._plot_los_probability(keep, tmp_path / "plos.png")
    try:
        for fig in keep.figures:
            titles = [ax.get_title() for ax in fig.axes]
            assert len(titles) == len(SCENARIOS) == len(SCENARIO_NAMES) + 1
            for title, record in zip(titles, SCENARIOS.values(), strict=True):
                assert title.startswith(f"{record.title} (TR 36.777 Table B-")
            assert len(fig.axes[-1].get_legend_handles_labels()[0]) >= 1
        assert math.isclose(keep.figures[0].get_size_inches()[0], len(SCENARIOS) * 5.0)
    finally:
        for fig in keep.figures:
            plt.close(fig)
