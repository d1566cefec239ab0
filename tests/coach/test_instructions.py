"""The instruction vocabulary: fixed order, and anything outside it named in the error."""

from __future__ import annotations

import numpy as np
import pytest

from coach.instructions import (CATEGORIES, Instruction, InstructionError, category_index)


def test_the_vocabulary_is_the_papers_in_a_fixed_order() -> None:
    # the order of every multi-label vector: data-set labels and model outputs rely on it
    assert CATEGORIES == ("brake", "accelerate", "stay_left", "stay_right", "turn")
    assert [category_index(c) for c in CATEGORIES] == list(range(5))


@pytest.mark.parametrize("category", ["Brake", "slow_down", ""])
def test_an_unknown_category_is_named(category) -> None:
    with pytest.raises(InstructionError, match=repr(category)):
        category_index(category)
    with pytest.raises(InstructionError, match=repr(category)):
        Instruction(t_s=1.0, car=0, category=category, source="oracle")


def test_an_unknown_source_is_named() -> None:
    with pytest.raises(InstructionError, match="'coach'"):
        Instruction(t_s=1.0, car=0, category="brake", source="coach")


def test_the_logs_know_the_same_vocabulary() -> None:
    # sim/ may not import coach/, so the recorder keeps its own copy of the names
    from sim.logs.schema import INSTRUCTION_CATEGORIES, INSTRUCTION_SOURCES
    from coach.instructions import SOURCES

    assert INSTRUCTION_CATEGORIES == CATEGORIES and INSTRUCTION_SOURCES == SOURCES


def test_the_seat_feels_braking_and_cornering_together() -> None:
    """Four cars at 30 m/s, felt twice a tenth of a second apart: one cruising, one braking at
    0.8 g, one turning at 0.8 g, one doing both (1.13 g together): only the last is at its
    limit; a fifth, sliding, has its hands full as well."""
    from coach.instructions import Seat

    seat = Seat()
    g = 9.81
    vx = np.full(5, 30.0)
    yaw_rate = np.array([0.0, 0.0, 0.8 * g / 30.0, 0.8 * g / 30.0, 0.0])
    vy = np.array([0.0, 0.0, 0.0, 0.0, 6.0])
    first = seat.hands_full(0.0, vx, vy, yaw_rate)
    assert first.tolist() == [False, False, False, False, True]  # nothing felt of braking yet
    braked = vx - np.array([0.0, 0.8, 0.0, 0.8, 0.0]) * g * 0.1
    np.testing.assert_allclose(seat.accel_mps2(0.1, braked, yaw_rate * 30.0 / braked)[:4],
                               np.array([0.0, 0.8, 0.8, 0.8 * np.sqrt(2.0)]) * g)
    seat = Seat()
    seat.hands_full(0.0, vx, vy, yaw_rate)
    assert seat.hands_full(0.1, braked, vy, yaw_rate * 30.0 / braked).tolist() == [
        False, False, False, True, True]
