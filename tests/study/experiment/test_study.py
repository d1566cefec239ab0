"""The study: its file checked before anything runs, subjects and batches, and a small study end to end read back from its logs."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from sim.logs.reader import read_log
from sim.logs.schema import TOPIC_INSTRUCTION, TOPIC_LAP
from study.cli import main
from coach.coaching import shipped_coach
from study.analysis.outcomes import read_trials
from study.experiment.protocol import StudyError, bundled_studies, load_study, subjects
from study.experiment.runner import chunks, log_path, pending

from tests.study.conftest import TINY, _file


@pytest.mark.parametrize("text, named", [
    ('[[groups]]\nname = "a"\ncondition = "hypnosis"\nsubjects = 2\n',
     "groups[0].condition = 'hypnosis': unknown condition"),
    ('[phases]\npractice = 0\n[[groups]]\nname = "a"\ncondition = "none"\nsubjects = 2\n',
     "phases.practice = 0 is out of range"),
    # a practice of one lap, from rest, leaves no flying lap for the baseline
    ('[phases]\npractice = 1\n[[groups]]\nname = "a"\ncondition = "none"\nsubjects = 2\n',
     "phases.practice = 1 is out of range [2, 50]"),
    ('[[groups]]\nname = "a"\ncondition = "model"\nsubjects = 2\ncheckpoint = "nowhere"\n',
     "groups[0].checkpoint = 'nowhere': no checkpoint there"),
    ('[[groups]]\nname = "a"\ncondition = "none"\nsubjects = 2\ncolour = "red"\n',
     "groups[0].colour: unknown key"),
    ('[[groups]]\nname = "a"\ncondition = "none"\nsubjects = 2\n'
     '[[groups]]\nname = "a"\ncondition = "oracle"\nsubjects = 2\n', "'a' is used twice"),
    ('seed = 1\n', "groups: a study needs at least one"),
    ('control = "b"\n[[groups]]\nname = "a"\ncondition = "none"\nsubjects = 2\n',
     "control = 'b' is not a group"),
    ('[[groups]]\nname = "a"\ncondition = "oracle"\nsubjects = 2\naccuracy = 1.5\n',
     "groups[0].accuracy = 1.5 is out of range [0.0, 1.0]"),
    ('[[groups]]\nname = "a"\ncondition = "mirror"\nsubjects = 2\naccuracy = 0.5\n',
     "groups[0].accuracy: only an oracle group has an accuracy"),
    ('[[groups]]\nname = "a"\ncondition = "none"\nsubjects = 2\nknows_signs = "yes"\n',
     "groups[0].knows_signs = 'yes' is not a bool"),
    ('[[groups]]\nname = "a"\ncondition = "none"\nsubjects = 2\ncontrol = "c"\n',
     "groups[0].control = 'c' is not another group"),
    ('sector_times = -1\n[[groups]]\nname = "a"\ncondition = "none"\nsubjects = 2\n',
     "sector_times = -1 is out of range"),
    ('sector_times = 2.5\n[[groups]]\nname = "a"\ncondition = "none"\nsubjects = 2\n',
     "sector_times = 2.5 is not a int"),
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
    assert set(bundled_studies()) >= {"paper", "demo", "arms", "mechanism"}
    mechanism = load_study("mechanism")
    assert mechanism.paired and (mechanism.subjects, mechanism.runs) == (16, 144)
    assert [(g.condition, g.accuracy, g.knows_signs) for g in mechanism.groups] == [
        ("none", 1.0, False), ("oracle", 1.0, False), ("oracle", 0.75, False),
        ("oracle", 0.5, False), ("random", 1.0, False), ("mirror", 1.0, False),
        ("none", 1.0, True), ("oracle", 1.0, True), ("model", 1.0, False)]
    # the ablation's coached group is compared with its own uncoached one
    assert mechanism.control_of(mechanism.group("ablation_oracle")) == "ablation_none"
    assert mechanism.control_of(mechanism.group("ablation_none")) == "none"
    for name in bundled_studies():
        load_study(name)
    # two cores: one batch per group (the model's seven, the uncoached eight)
    batches = chunks(cfg, 2)
    assert sorted((c.group, len(c.ids)) for c in batches) == [("model", 7), ("none", 8)]
    assert sorted(i for c in batches for i in c.ids) == list(range(15))


def test_a_lap_timer_display_reaches_every_session_and_sets_the_study_apart(
        tmp_path: Path) -> None:
    text = '[[groups]]\nname = "a"\ncondition = "none"\nsubjects = 2\n'
    plain = load_study(_file(tmp_path, text))
    (tmp_path / "timed").mkdir()
    timed = load_study(_file(tmp_path / "timed", "sector_times = 3\n" + text))
    assert (plain.sector_times, timed.sector_times) == (0, 3)
    assert plain.digest() != timed.digest()
    from study.experiment.runner import session_of

    for cfg, shown in ((plain, 0), (timed, 3)):
        session = session_of(cfg, chunks(cfg, 1)[0], tmp_path, "")
        assert session.sector_times == shown
        assert session.metadata.get("sector_times") == (str(shown) if shown else None)


@pytest.mark.slow
def test_each_subject_is_logged_with_its_group_and_the_phase_of_each_lap(tiny) -> None:
    cfg, out = tiny
    for s in subjects(cfg):
        log = read_log(log_path(out, s.id))
        meta = log.metadata
        assert (meta["subject"], meta["group"], meta["condition"]) == (str(s.id), s.group,
                                                                       s.condition)
        assert meta["study_digest"] == cfg.digest()
        laps = log.topics[TOPIC_LAP]
        assert list(laps["lap"]) == [0, 1, 2, 3]
        assert list(laps["phase"]) == ["practice", "practice", "training", "retention"]
        said = log.topics.get(TOPIC_INSTRUCTION)
        if s.condition == "none":
            assert said is None
            continue
        # the placebo spoke, and only in the training lap (between lap 1's end and lap 2's)
        ends_s = laps["log_time_ns"] * 1e-9
        assert said["t"].size >= 5 and set(said["source"]) == {"placebo"}
        assert np.all((said["t"] > ends_s[1]) & (said["t"] <= ends_s[2]))


@pytest.mark.slow
def test_the_report_is_complete_and_a_finished_study_is_kept(tiny, tmp_path: Path,
                                                              capsys) -> None:
    cfg, out = tiny
    report = out / "report"
    md = (report / "report.md").read_text(encoding="utf-8")
    html = (report / "report.html").read_text(encoding="utf-8")
    for png in ("lap_time.png", "out_of_bounds.png"):
        assert (report / png).stat().st_size > 10_000 and png in md and png in html
    for text in ("Analysis, stated before the results", "Learning curves",
                 "Unfinished laps as an outcome", "Sensitivity: unfinished laps counted",
                 "Per phase: normalised lap time", "Per phase: time out of bounds", "Hedges g",
                 "permutation p", "mixed-effects p", "80% power", 'name = "tiny"',
                 "study digest " + cfg.digest(), "trackcoach 0.",
                 # the command hands the report the corners of the study's own line
                 "Offs in training by corner", "corner 6 (apex 2160 m)"):
        assert text in md, text
    assert "<table>" in html and "Per phase: normalised lap time" in html
    trials = read_trials(cfg, [log_path(out, s.id) for s in subjects(cfg)])
    # each subject against its own flying practice lap: 1 there, by construction; trial 1,
    # from rest, is slower
    np.testing.assert_allclose(trials.lap_time[:, 1], 1.0)
    np.testing.assert_allclose(trials.out_of_bounds[:, 1], 0.0)
    assert np.all(trials.lap_time[:, 0] > 1.0)
    assert np.all(np.isfinite(trials.lap_time_s))
    # run again: every log is there, nothing is driven; a lost log is the batch driven again
    # (in a copy: the fixture's folder is read by other tests, perhaps in parallel)
    out = tmp_path / "study"
    shutil.copytree(tiny[1], out)
    report = out / "report"
    assert pending(cfg, out, 2) == []
    stamp = log_path(out, 0).stat().st_mtime_ns
    capsys.readouterr()
    assert main(["study", "--config", str(out / "study.toml"), "--out", str(out)]) == 0
    assert log_path(out, 0).stat().st_mtime_ns == stamp
    said = capsys.readouterr().out
    assert "review     trackcoach view " in said and "reported again" in said
    # reported again, it states no drive time (this call's seconds are not the drive's)
    assert "driven in" in md and "driven in" not in (report / "report.md").read_text()
    moved = log_path(out, 1).with_suffix(".kept")
    log_path(out, 1).rename(moved)
    try:
        assert [c.ids for c in pending(cfg, out, 2)] == [(1,)]
    finally:
        moved.rename(log_path(out, 1))


@pytest.mark.slow
def test_another_studys_folder_is_refused(tiny, tmp_path: Path, capsys) -> None:
    cfg, out = tiny
    other = _file(tmp_path, TINY.replace("seed = 4", "seed = 5"))
    assert main(["study", "--config", str(other), "--out", str(out)]) == 2
    assert "holds another study" in capsys.readouterr().err


@pytest.mark.slow
def test_a_paired_study_drives_twins_alike_until_the_coach_speaks(tmp_path: Path) -> None:
    text = ('name = "twins"\ndesign = "paired"\nseed = 2\nsubjects = 2\n'
            '[phases]\npractice = 2\ntraining = 1\nretention = 1\n'
            '[[groups]]\nname = "none"\ncondition = "none"\n'
            '[[groups]]\nname = "mirror"\ncondition = "mirror"\n')
    path = _file(tmp_path, text)
    out = tmp_path / "out"
    assert main(["study", "--config", str(path), "--out", str(out), "--workers", "2"]) == 0
    for subject in range(2):
        none = read_log(log_path(out, subject, "none"))
        mirror = read_log(log_path(out, subject, "mirror"))
        assert none.metadata["design"] == "paired" and mirror.metadata["condition"] == "mirror"
        said = mirror.topics[TOPIC_INSTRUCTION]
        assert said["t"].size > 0 and set(said["source"]) == {"mirror"}
        assert TOPIC_INSTRUCTION not in none.topics
        # the same student from the same state with the same seeds: the practice laps are the
        # same sample for sample, to the last bit, and the lap times with them
        a, b = none.topics["/vehicle/state"], mirror.topics["/vehicle/state"]
        practice = a["lap"] < 2
        k = int(practice.sum())
        assert k > 1000 and np.array_equal(b["lap"][:k], a["lap"][practice])
        for name in ("x", "y", "vx", "yaw"):
            assert np.array_equal(a[name][practice], b[name][:k]), name
        assert np.array_equal(none.topics[TOPIC_LAP]["lap_time"][:2],
                              mirror.topics[TOPIC_LAP]["lap_time"][:2])
        # and once the mirror speaks they part
        assert not np.array_equal(a["x"][~practice][:2000], b["x"][~(b["lap"] < 2)][:2000])
    report = (out / "report" / "report.md").read_text()
    assert "Within subjects" in report and "sign-flip p" in report


def test_publishing_is_refused_from_a_tree_with_changes_not_committed(
        tmp_path: Path, capsys, monkeypatch) -> None:
    import study.analysis.publish as publish

    out, dest = tmp_path / "out", tmp_path / "results"
    for record, named in (({"commit": "0123abc", "dirty": True}, "changes not committed"),
                          ({"commit": None, "dirty": None}, "not a git checkout")):
        monkeypatch.setattr(publish, "provenance", lambda record=record: record)
        assert main(["study", "--config", "paper", "--out", str(out), "--publish",
                     str(dest)]) == 2
        err = capsys.readouterr().err.strip()
        assert named in err and str(dest) in err and len(err.splitlines()) == 1
        # refused before anything is driven or written
        assert not out.exists() and not dest.exists()


@pytest.mark.slow
def test_a_published_report_names_its_commit_and_command(tiny, tmp_path: Path, capsys,
                                                         monkeypatch) -> None:
    import json

    import study.analysis.publish as publish

    cfg, out = tiny
    mine = tmp_path / "study"
    shutil.copytree(out, mine)  # reported again here: the fixture's report stays as it was
    monkeypatch.setattr(publish, "provenance", lambda: {"commit": "0123abc", "dirty": False})
    dest = tmp_path / "docs" / "results" / "tiny"
    dest.mkdir(parents=True)
    (dest / "README.md").write_text("how it was run\n")
    argv = ["study", "--config", str(mine / "study.toml"), "--out", str(mine), "--publish",
            str(dest)]
    assert main(argv) == 0
    assert "published  " in capsys.readouterr().out
    assert sorted(p.name for p in dest.iterdir()) == [
        "README.md", "lap_time.png", "out_of_bounds.png", "report.html", "report.md",
        "results.json"]
    assert (dest / "README.md").read_text() == "how it was run\n"  # its own files left alone
    md = (dest / "report.md").read_text()
    assert "commit 0123abc" in md and f"made by `trackcoach study --config {mine}" in md
    assert md == (mine / "report" / "report.md").read_text()
    numbers = json.loads((dest / "results.json").read_text())
    assert numbers["commit"] == "0123abc" and numbers["command"].startswith("trackcoach study")
    assert numbers["digest"] == cfg.digest()
