"""A student's learning from what it perceives: credit from its lap time, caution from its offs, daring and familiarity from its clean passes, an instruction's meaning sized by its uncertainty and trust."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from drivers.learning import (DIM, LATERAL, TECHNIQUE, Heard, Knowledge, LearningParams,
                              Perception, explore, hear, learn)

CORNERS = 3
P = LearningParams()
SD = [4.0, 0.03, 2.0, 0.5, 0.5, 0.5, 6.0]  # in TECHNIQUE's order
FLOOR = [1.0, 0.005, 0.5, 0.1, 0.1, 0.1, 1.5]


def _knowledge(**kw) -> Knowledge:
    base = dict(technique=np.zeros((CORNERS, len(TECHNIQUE))),
                sd=np.tile(SD, (CORNERS, 1)), floor_sd=np.tile(FLOOR, (CORNERS, 1)),
                explicit=np.zeros((CORNERS, len(TECHNIQUE))), trust=0.6, baseline_s=100.0)
    base.update(kw)
    return Knowledge(**base)


def _seen(lap_time_s=100.0, trial=None, off_side=(0, 0, 0), passed=(True,) * CORNERS,
          heard=()) -> Perception:
    return Perception(lap_time_s, np.zeros((CORNERS, len(TECHNIQUE))) if trial is None
                      else trial, np.array(off_side), np.array(passed), tuple(heard))


def _rng():
    return np.random.default_rng(0)


def test_a_faster_lap_keeps_what_it_tried_and_a_slower_one_takes_it_back() -> None:
    trial = np.zeros((CORNERS, len(TECHNIQUE)))
    trial[1, DIM["turn_early_m"]] = 1.0
    no_dare = LearningParams(dare_step=0.0)
    faster = learn(_knowledge(), _seen(99.0, trial), no_dare, _rng())
    slower = learn(_knowledge(), _seen(101.0, trial), no_dare, _rng())
    d = DIM["turn_early_m"]
    assert faster.technique[1, d] > 0.0 > slower.technique[1, d]
    assert faster.technique[1, d] == pytest.approx(-slower.technique[1, d])
    # nothing it did not try moves, and a first lap (no expectation yet) credits nothing
    assert np.count_nonzero(faster.technique) == 1
    first = learn(_knowledge(baseline_s=float("nan")), _seen(99.0, trial), no_dare, _rng())
    assert np.all(first.technique == 0.0) and first.baseline_s == 99.0


def test_an_off_is_blamed_by_uncertainty_toward_caution() -> None:
    sd = np.tile(SD, (CORNERS, 1))
    sd[2, DIM["brake_late_m"]] = 8.0  # least sure of its braking point in corner 2
    after = learn(_knowledge(sd=sd), _seen(off_side=(0, 0, 1), passed=(True,) * 3),
                  LearningParams(dare_step=0.0), _rng())
    moved = after.technique[2]
    assert moved[DIM["brake_late_m"]] < 0.0 and moved[DIM["grip"]] < 0.0  # earlier, slower
    assert all(moved[DIM[x]] == 0.0 for x in LATERAL)  # its side says nothing of the line
    assert moved[DIM["turn_early_m"]] == 0.0  # under braking the turn-in is not blamed
    # in units of its uncertainty, the braking point takes most of the blame
    share = np.abs(moved) / sd[2]
    assert share[DIM["brake_late_m"]] > share[DIM["grip"]]
    wide = learn(_knowledge(sd=sd), Perception(
        100.0, np.zeros((CORNERS, len(TECHNIQUE))), np.array([0, 0, 1]), np.ones(3, bool), (),
        np.array([False, False, True])), LearningParams(dare_step=0.0), _rng()).technique[2]
    # running wide once turned in: less grip and a later turn-in, the braking point kept
    assert wide[DIM["grip"]] < 0.0 and wide[DIM["turn_early_m"]] < 0.0
    assert wide[DIM["brake_late_m"]] == 0.0
    assert np.all(after.technique[:2] == 0.0)  # the corners it stayed on are not blamed
    assert np.all(after.sd[2] == sd[2])  # nor is it any surer of the corner it went off at


def test_a_wheel_over_an_edge_moves_that_part_of_its_line_away_from_it() -> None:
    edge = np.zeros((CORNERS, len(LATERAL)))
    edge[1, LATERAL.index("entry_n_m")] = -1.0  # the right edge, before its turn-in at corner 1
    edge[2, LATERAL.index("apex_n_m")] = 1.0  # the left edge at corner 2's apex
    sd = np.tile(SD, (CORNERS, 1))
    sd[2, DIM["apex_n_m"]] = 0.8
    quiet = LearningParams(dare_step=0.0, edge_step=0.5)
    seen = Perception(100.0, np.zeros((CORNERS, len(TECHNIQUE))), np.zeros(CORNERS),
                      np.ones(CORNERS, bool), edge_side=edge)
    after = learn(_knowledge(sd=sd), seen, quiet, _rng()).technique
    # away from the edge it touched (positive: left), by its uncertainty about that part
    assert after[1, DIM["entry_n_m"]] == pytest.approx(0.5 * SD[DIM["entry_n_m"]])
    assert after[2, DIM["apex_n_m"]] == pytest.approx(-0.5 * 0.8)
    # nothing else: not the other parts, not its braking or its grip, not the other corners
    assert np.count_nonzero(after) == 2
    # none seen is nothing seen
    none = learn(_knowledge(sd=sd), replace(seen, edge_side=np.zeros_like(edge)), quiet, _rng())
    assert np.all(none.technique == 0.0)


def test_a_wheel_over_an_edge_leaves_it_as_much_more_room_from_that_edge_there() -> None:
    over = np.zeros((CORNERS, 2))
    over[1, 1] = 0.35  # its wheel went 0.35 m over the right edge at corner 1
    seen = Perception(100.0, np.zeros((CORNERS, len(TECHNIQUE))), np.zeros(CORNERS),
                      np.ones(CORNERS, bool), edge_over_m=over)
    first = learn(_knowledge(), seen, P, _rng())
    assert first.edge_room_m[1, 1] == pytest.approx(0.35)
    assert np.count_nonzero(first.edge_room_m) == 1
    # it adds up, whatever it is sure of and whatever it means to do there
    surer = _knowledge(sd=np.tile(FLOOR, (CORNERS, 1)), technique=np.ones((CORNERS,
                                                                          len(TECHNIQUE))))
    again = learn(replace(surer, edge_room_m=first.edge_room_m), seen, P, _rng())
    assert again.edge_room_m[1, 1] == pytest.approx(0.7)
    # nothing seen keeps what it had (none yet stays none)
    assert learn(_knowledge(), _seen(), P, _rng()).edge_room_m is None
    kept = learn(first, _seen(), P, _rng()).edge_room_m
    assert np.array_equal(kept, first.edge_room_m)


def test_clean_passes_make_it_surer_and_bolder_along_a_practice_curve() -> None:
    k = _knowledge()
    grips = []
    for _ in range(40):
        k = learn(k, _seen(), P, _rng())
        grips.append(k.technique[0, DIM["grip"]])
    assert np.all(k.sd >= k.floor_sd) and np.allclose(k.sd[:, DIM["brake_late_m"]], 1.0)
    steps = np.diff(grips)
    assert np.all(steps > 0.0) and steps[0] > 3 * steps[-1]  # bolder, by less and less
    assert k.technique[0, DIM["brake_late_m"]] > 0.0  # braking later
    assert all(np.all(k.technique[:, DIM[x]] == 0.0) for x in LATERAL)  # no bolder side


def test_an_instruction_moves_what_its_word_names_by_uncertainty_and_trust() -> None:
    k = _knowledge()
    told = hear(k, Heard(1, "brake"), P)
    d = DIM["brake_late_m"]
    # the belief update, sampled: the best value drawn from the student's belief, weighted by how
    # likely the coach says "earlier" (right with probability trust) given it
    rng = np.random.default_rng(0)
    best = k.sd[1, d] * rng.standard_normal(400_000)
    weight = np.where(best < 0.0, k.trust, 1.0 - k.trust)
    mean = np.average(best, weights=weight)
    spread = np.sqrt(np.average((best - mean) ** 2, weights=weight))
    assert told.technique[1, d] == pytest.approx(mean, rel=0.02)
    assert told.sd[1, d] == pytest.approx(spread, rel=0.01)
    assert np.count_nonzero(told.technique) == 1
    for trust in (0.5, 0.3):  # at even odds or below, it ignores the coach
        assert hear(_knowledge(trust=trust), Heard(1, "brake"), P).technique[1, d] == 0.0
    sure = _knowledge(sd=k.sd / 4)  # a sure student moves a quarter as far
    assert hear(sure, Heard(1, "brake"), P).technique[1, d] == \
        pytest.approx(told.technique[1, d] / 4)
    for word, (name, sign) in (("stay_left", ("apex_n_m", 1)), ("stay_right", ("apex_n_m", -1)),
                               ("accelerate", ("throttle_late_m", -1)),
                               ("turn", ("turn_early_m", 1))):
        moved = hear(k, Heard(0, word), P).technique[0, DIM[name]]
        assert np.sign(moved) == sign, word
    # a word about its lateral position is about the part of the corner it was heard in
    for part in LATERAL:
        moved = hear(k, Heard(0, "stay_right", part=part), P).technique[0]
        assert moved[DIM[part]] < 0.0 and np.count_nonzero(moved) == 1, part
    assert hear(k, Heard(0, "brake", part="exit_n_m"), P).technique[0, DIM["brake_late_m"]] < 0


def test_what_it_was_told_fades_to_its_consolidated_share() -> None:
    params = LearningParams(dare_step=0.0, familiarity=0.0)
    k = hear(_knowledge(), Heard(0, "stay_left"), params)
    step = k.technique[0, DIM["apex_n_m"]]
    kept = []
    for _ in range(30):
        k = learn(k, _seen(), params, _rng())
        kept.append(k.technique[0, DIM["apex_n_m"]])
    assert kept[0] < step and np.all(np.diff(kept) <= 0.0)
    assert kept[-1] == pytest.approx(params.consolidated * step, rel=1e-6)


def test_trust_follows_how_the_laps_with_advice_went_as_it_perceives_them() -> None:
    heard = (Heard(0, "brake"),)
    rng = np.random.default_rng(1)
    good = [learn(_knowledge(), _seen(98.5, heard=heard), P, rng).trust for _ in range(400)]
    bad = [learn(_knowledge(), _seen(101.5, heard=heard), P, rng).trust for _ in range(400)]
    assert np.mean(good) > 0.6 > np.mean(bad)
    assert np.std(good) > 0.0  # its sense of a lap is noisy
    assert learn(_knowledge(), _seen(98.5), P, rng).trust == 0.6  # no advice, no change


def test_an_off_where_advice_made_it_bolder_takes_that_advice_back_and_costs_the_coach_trust(
        ) -> None:
    exact = LearningParams(dare_step=0.0, familiarity=0.0, perception_sd=0.0)
    d = DIM["brake_late_m"]
    # told to brake later at corner 1 ("accelerate" heard on the brake), then off there under
    # braking: it takes back what it still held of the change, and trusts the coach less
    told = hear(_knowledge(), Heard(1, "accelerate", braking=True), exact)
    assert told.technique[1, d] > 0.0
    off = learn(told, _seen(100.0, off_side=(0, 1, 0), heard=(Heard(1, "accelerate",
                                                                     braking=True),)),
                exact, _rng())
    assert off.explicit[1, d] == 0.0
    assert off.technique[1, d] < 0.0  # the change undone, and the off's caution on top
    assert off.trust < told.trust
    # the same off after advice that made it more cautious there (brake earlier) keeps it, and
    # the lap on time leaves trust as it was
    careful = hear(_knowledge(), Heard(1, "brake"), exact)
    kept = learn(careful, _seen(100.0, off_side=(0, 1, 0), heard=(Heard(1, "brake"),)), exact,
                 _rng())
    assert kept.explicit[1, d] == pytest.approx(careful.explicit[1, d] * exact.fade)
    assert kept.trust == careful.trust
    # an off elsewhere does not touch the advice at corner 1
    away = learn(told, _seen(100.0, off_side=(1, 0, 0)), exact, _rng())
    assert away.explicit[1, d] == pytest.approx(told.explicit[1, d] * exact.fade)
    assert away.trust == told.trust


def _left_after_learning_alone(corners: int, sector_of=None, laps: int = 30,
                               seeds: int = 40) -> float:
    """A world of the tests' own: each corner's turn-in error costs time quadratically and the
    student perceives only its lap time (and, with ``sector_of``, the sums of its sectors'
    corners: a lap timer's sector times). The mean error left after ``laps`` laps."""
    d = DIM["turn_early_m"]
    left = []
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        sd = np.zeros((corners, len(TECHNIQUE)))
        sd[:, d] = 1.0  # one dimension a corner varied, as sure of each
        k = Knowledge(technique=np.zeros_like(sd), sd=sd, floor_sd=sd,
                      explicit=np.zeros_like(sd), trust=0.5)
        best = np.zeros_like(sd)
        best[:, d] = 1.0  # hidden from the student
        params = LearningParams(dare_step=0.0, familiarity=0.0, credit_rate=0.5)
        for _ in range(laps):
            trial = explore(k, params, rng)
            cost = ((k.technique + trial - best) ** 2).sum(axis=1)
            shown = None if sector_of is None else 25.0 + np.bincount(sector_of, weights=cost)
            k = learn(k, Perception(100.0 + float(cost.sum()), trial, np.zeros(corners),
                                    np.ones(corners, bool), sector_s=shown,
                                    sector_of=sector_of), params, rng)
        left.append(float(np.abs(1.0 - k.technique[:, d]).mean()))
    return float(np.mean(left))


def test_the_more_it_varies_at_once_the_slower_it_learns_from_lap_times() -> None:
    # learning one dimension alone, it closes most of its error; varying twelve at once (its
    # whole lap), each closes far less in as many laps
    alone, together = _left_after_learning_alone(1), _left_after_learning_alone(12)
    assert alone < 0.5 and together > 1.5 * alone


def test_sector_times_credit_each_sector_s_own_corners() -> None:
    trial = np.zeros((CORNERS, len(TECHNIQUE)))
    d = DIM["turn_early_m"]
    trial[0, d] = trial[2, d] = 1.0
    no_dare = LearningParams(dare_step=0.0)
    k = _knowledge(sector_baseline_s=np.array([50.0, 50.0]))
    # the first sector (corners 0 and 1) came out faster, the second (corner 2) slower
    seen = Perception(100.0, trial, np.zeros(CORNERS), np.ones(CORNERS, bool),
                      sector_s=np.array([49.5, 50.5]), sector_of=np.array([0, 0, 1]))
    after = learn(k, seen, no_dare, _rng())
    assert after.technique[0, d] > 0.0 > after.technique[2, d]
    # the lap alone (the same time as expected) would have credited nothing
    alone = learn(k, _seen(100.0, trial), no_dare, _rng())
    assert np.all(alone.technique == 0.0)
    # its expectation of each sector follows what it saw; a first display sets it
    assert after.sector_baseline_s[0] < 50.0 < after.sector_baseline_s[1]
    first = learn(_knowledge(), seen, no_dare, _rng())
    np.testing.assert_array_equal(first.sector_baseline_s, [49.5, 50.5])


def test_a_lap_timer_s_sector_times_make_it_learn_faster_alone() -> None:
    # twelve corners in four sectors of three: with the sector times shown, each dimension's
    # credit is muddied by two other corners, not eleven
    with_sectors = _left_after_learning_alone(12, sector_of=np.arange(12) // 3)
    assert with_sectors < 0.7 * _left_after_learning_alone(12)
