"""The study: its file checked before anything runs, subjects and batches, the placebo and the phase gate, the statistics, and a small study end to end read back from its logs."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from coach.instructions import CATEGORIES, Instruction
from coach.placebo import PlaceboTeacher
from sim.logs.reader import read_log
from sim.logs.schema import TOPIC_INSTRUCTION, TOPIC_LAP
from study.cli import main
from coach.coaching import PhaseGate, shipped_coach
from study.analysis.outcomes import read_trials
from study.experiment.protocol import StudyError, bundled_studies, load_study, subjects
from study.experiment.runner import chunks, log_path, pending
from study.analysis.statistics import compare, hedges_g, mixed_effects, subjects_for_power

from tests.study.conftest import TINY, _file


@pytest.mark.parametrize("text, named", [
    ('[[groups]]\nname = "a"\ncondition = "hypnosis"\nsubjects = 2\n',
     "groups[0].condition = 'hypnosis': unknown condition"),
    ('[phases]\npractice = 0\n[[groups]]\nname = "a"\ncondition = "none"\nsubjects = 2\n',
     "phases.practice = 0 is out of range"),
    ('[[groups]]\nname = "a"\ncondition = "model"\nsubjects = 2\ncheckpoint = "nowhere"\n',
     "groups[0].checkpoint = 'nowhere': no checkpoint there"),
    ('[[groups]]\nname = "a"\ncondition = "none"\nsubjects = 2\ncolour = "red"\n',
     "groups[0].colour: unknown key"),
    ('[[groups]]\nname = "a"\ncondition = "none"\nsubjects = 2\n'
     '[[groups]]\nname = "a"\ncondition = "oracle"\nsubjects = 2\n', "'a' is used twice"),
    ('seed = 1\n', "groups: a study needs at least one"),
    ('control = "b"\n[[groups]]\nname = "a"\ncondition = "none"\nsubjects = 2\n',
     "control = 'b' is not a group"),
])
def test_a_bad_study_file_is_one_line_naming_file_and_field_before_any_run(
        tmp_path: Path, capsys, text: str, named: str) -> None:
    path = _file(tmp_path, text)
    with pytest.raises(StudyError, match=None) as info:
        load_study(path)
    assert str(path) in str(info.value) and named in str(info.value)
    out = tmp_path / "out"
    assert main(["study", "--config", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("trackcoach: error: ") and named in err and "\n" not in err
    assert not out.exists()  # nothing was driven, not even the folder made


def test_the_default_study_is_the_papers_and_subjects_are_assigned_at_random() -> None:
    cfg = load_study("paper")
    assert [(g.name, g.condition, g.subjects) for g in cfg.groups] == \
        [("model", "model", 7), ("none", "none", 8)]
    assert (cfg.practice, cfg.training, cfg.retention) == (2, 8, 2)
    assert cfg.phase_of_lap() == ["practice"] * 2 + ["training"] * 8 + ["retention"] * 2
    assert Path(cfg.group("model").checkpoint) == shipped_coach()
    people = subjects(cfg)
    assert sorted(s.id for s in people) == list(range(15))
    model = [s.id for s in people if s.group == "model"]
    assert len(model) == 7 and model != list(range(7))  # a permutation, not the first seven
    assert [s.id for s in subjects(cfg)] == [s.id for s in people]  # the seed decides
    assert set(bundled_studies()) >= {"paper", "demo", "arms"}
    for name in bundled_studies():
        load_study(name)
    # two cores: one batch per group (the model's seven, the uncoached eight)
    batches = chunks(cfg, 2)
    assert sorted((c.group, len(c.ids)) for c in batches) == [("model", 7), ("none", 8)]
    assert sorted(i for c in batches for i in c.ids) == list(range(15))


def test_the_placebo_speaks_when_the_model_would_and_says_anything() -> None:
    class Yoke:
        def __init__(self):
            self.k = 0

        def watch(self, obs, throttle, brake):
            self.k += 1
            return [Instruction(0.1 * self.k, self.k % 3, "brake", "model", (0.9,) * 5)]

    placebo = PlaceboTeacher(Yoke(), seed=0)
    said = [placebo.watch(None, None, None)[0] for _ in range(2000)]
    assert [i.t_s for i in said] == pytest.approx([0.1 * k for k in range(1, 2001)])
    assert [i.car for i in said] == [k % 3 for k in range(1, 2001)]
    assert {i.source for i in said} == {"placebo"}
    counts = np.array([sum(i.category == c for i in said) for c in CATEGORIES])
    assert np.all(np.abs(counts - 400) < 4 * math.sqrt(400 * 0.8))  # uniform, whatever the model said


def test_the_coach_is_heard_only_in_the_coached_laps() -> None:
    class Everyone:
        def watch(self, obs, throttle, brake):
            return [Instruction(1.0, car, "turn", "oracle") for car in range(4)]

    gate = PhaseGate(Everyone(), 2, 5)
    obs = SimpleNamespace(position=SimpleNamespace(lap=np.array([0, 2, 4, 5])))
    assert [i.car for i in gate.watch(obs, None, None)] == [1, 2]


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


def test_each_subject_is_logged_with_its_group_and_the_phase_of_each_lap(tiny) -> None:
    cfg, out = tiny
    for s in subjects(cfg):
        log = read_log(log_path(out, s.id))
        meta = log.metadata
        assert (meta["subject"], meta["group"], meta["condition"]) == (str(s.id), s.group,
                                                                       s.condition)
        assert meta["study_digest"] == cfg.digest()
        laps = log.topics[TOPIC_LAP]
        assert list(laps["lap"]) == [0, 1, 2]
        assert list(laps["phase"]) == ["practice", "training", "retention"]
        said = log.topics.get(TOPIC_INSTRUCTION)
        if s.condition == "none":
            assert said is None
            continue
        # the placebo spoke, and only in the training lap (between lap 0's end and lap 1's)
        ends_s = laps["log_time_ns"] * 1e-9
        assert said["t"].size >= 5 and set(said["source"]) == {"placebo"}
        assert np.all((said["t"] > ends_s[0]) & (said["t"] <= ends_s[1]))


def test_the_report_is_complete_and_a_finished_study_is_kept(tiny, capsys) -> None:
    cfg, out = tiny
    report = out / "report"
    md = (report / "report.md").read_text(encoding="utf-8")
    html = (report / "report.html").read_text(encoding="utf-8")
    for png in ("lap_time.png", "out_of_bounds.png"):
        assert (report / png).stat().st_size > 10_000 and png in md and png in html
    for text in ("Per phase: normalised lap time", "Per phase: time out of bounds", "Hedges g",
                 "permutation p", "mixed-effects p", "80% power", 'name = "tiny"',
                 "study digest " + cfg.digest(), "trackcoach 0."):
        assert text in md, text
    assert "<table>" in html and "Per phase: normalised lap time" in html
    trials = read_trials(cfg, [log_path(out, s.id) for s in subjects(cfg)])
    # each subject against its own practice lap: 1 there, by construction
    np.testing.assert_allclose(trials.lap_time[:, 0], 1.0)
    np.testing.assert_allclose(trials.out_of_bounds[:, 0], 0.0)
    assert np.all(np.isfinite(trials.lap_time_s))
    # run again: every log is there, nothing is driven; a lost log is the batch driven again
    assert pending(cfg, out, 2) == []
    stamp = log_path(out, 0).stat().st_mtime_ns
    capsys.readouterr()
    assert main(["study", "--config", str(out / "study.toml"), "--out", str(out)]) == 0
    assert log_path(out, 0).stat().st_mtime_ns == stamp
    assert "review     trackcoach view " in capsys.readouterr().out
    moved = log_path(out, 1).with_suffix(".kept")
    log_path(out, 1).rename(moved)
    try:
        assert [c.ids for c in pending(cfg, out, 2)] == [(1,)]
    finally:
        moved.rename(log_path(out, 1))


def test_another_studys_folder_is_refused(tiny, tmp_path: Path, capsys) -> None:
    cfg, out = tiny
    other = _file(tmp_path, TINY.replace("seed = 4", "seed = 5"))
    assert main(["study", "--config", str(other), "--out", str(out)]) == 2
    assert "holds another study" in capsys.readouterr().err
