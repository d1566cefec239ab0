"""The instruction vocabulary: fixed order, and anything outside it named in the error."""

from __future__ import annotations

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
