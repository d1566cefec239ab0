"""A study's statistics against textbook values: power, Hedges' g, bootstrap intervals, the mixed-effects model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from study.analysis.statistics import compare, hedges_g, mixed_effects, subjects_for_power


def test_statistics_against_known_values() -> None:
    # the textbook sample sizes of a two-sided t-test at 80% power: d 0.5 -> 64, 0.8 -> 26
    assert subjects_for_power(0.5) == 64 and subjects_for_power(0.8) == 26
    assert subjects_for_power(1e-6) == math.inf and math.isnan(subjects_for_power(math.nan))
    a, b = np.array([1.0, 2.0, 3.0, 4.0]), np.array([2.0, 3.0, 4.0, 5.0, 6.0])
    d = (a.mean() - b.mean()) / math.sqrt((3 * a.var(ddof=1) + 4 * b.var(ddof=1)) / 7)
    assert hedges_g(a, b) == pytest.approx(d * (1 - 3 / (4 * 9 - 9)))
    rng = np.random.default_rng(3)
    big = compare(rng.normal(1.0, 0.1, 8), rng.normal(0.0, 0.1, 8), np.zeros((8, 1)),
                  np.zeros((8, 1)))
    assert big.ci_low > 0.8 and big.ci_high < 1.2 and big.permutation_p < 0.001
    # the same population in both arms: over many studies the interval holds zero ~95% of times
    held = [compare(rng.normal(0, 1, 8), rng.normal(0, 1, 7), np.zeros((8, 1)),
                    np.zeros((7, 1)), seed=k).ci_includes_zero for k in range(60)]
    assert 0.8 <= np.mean(held) <= 1.0
    # the mixed-effects model sees a group effect of laps with a subject's own offset in them
    offsets = rng.normal(0, 0.05, 16)
    trials = offsets[:, None] + rng.normal(0, 0.01, (16, 6)) + np.repeat([0.2, 0.0], 8)[:, None]
    effect, p = mixed_effects(trials, np.repeat([1.0, 0.0], 8))
    assert effect == pytest.approx(0.2, abs=0.06) and p < 0.01


def test_the_rank_correlation_of_accuracy_with_the_effect_and_its_interval() -> None:
    from study.analysis.statistics import rank_correlation

    rng = np.random.default_rng(3)
    levels = np.array([1.0, 0.75, 0.5, 0.0])
    # every step up in accuracy a second faster, subject noise of 0.3 s: rho -1, sure of it
    ordered = -levels[None, :] * 3.0 + 0.3 * rng.standard_normal((16, 4))
    got = rank_correlation(ordered, levels, seed=1)
    assert got.n == 16 and got.rho == pytest.approx(-1.0)
    assert got.ci_high < 0.0
    # no effect of accuracy at all: the interval holds 0
    flat = rng.standard_normal((16, 4))
    got = rank_correlation(flat, levels, seed=1)
    assert got.ci_low < 0.0 < got.ci_high
    # a subject missing a condition is left out; too few subjects or levels: no figure
    ordered[0, 2] = np.nan
    assert rank_correlation(ordered, levels).n == 15
    assert np.isnan(rank_correlation(ordered[:2], levels).rho)
    assert np.isnan(rank_correlation(ordered[:, :2], levels[:2]).rho)


def test_the_dose_response_line_predicts_the_effect_at_another_accuracy() -> None:
    from study.analysis.teacher_accuracy import dose_response

    rng = np.random.default_rng(4)
    levels = np.array([1.0, 0.77, 0.53, 0.15])
    # each unit of accuracy 0.02 faster (normalised), from +0.01 at none, subject noise 0.004
    effects = 0.01 - 0.02 * levels[None, :] + 0.004 * rng.standard_normal((16, 4))
    got = dose_response(effects, levels, at=0.6, seed=2)
    assert got.n == 16 and got.slope == pytest.approx(-0.02, abs=0.004)
    assert got.ci_low < 0.01 - 0.02 * 0.6 < got.ci_high
    assert got.ci_high - got.ci_low < 0.005
    # far outside the controls' accuracies the band widens
    wide = dose_response(effects, levels, at=-1.0, seed=2)
    assert wide.ci_high - wide.ci_low > got.ci_high - got.ci_low
    # one accuracy, or a single subject: no line
    assert np.isnan(dose_response(effects[:, :1], levels[:1], at=0.5).predicted)
    assert np.isnan(dose_response(effects[:1], levels, at=0.5).predicted)
