"""A study's outcomes and report from its logs, on logs written as the runner writes them: each subject measured against its own practice, the groups compared per phase, every file of the report written."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim.logs.schema import TOPIC_INSTRUCTION, TOPIC_LAP, software_version
from sim.logs.writer import LogWriter
from study.analysis.outcomes import read_trials
from study.analysis.report import FIGURES, write_report
from study.experiment.protocol import StudyError, load_study, subjects
from study.experiment.runner import log_path

STUDY = """name = "synthetic"
seed = 3
[phases]
practice = 2
training = 3
retention = 2

[[groups]]
name = "told"
condition = "oracle"
subjects = 4

[[groups]]
name = "none"
condition = "none"
subjects = 4
"""
BASE_S = 100.0
GAIN = 0.05  # the told group's training and retention laps: 5% under its own practice


def write_logs(cfg, folder: Path) -> list[Path]:
    """One log per subject with the runner's metadata and /lap phases: a subject's own pace
    (its number), the told group GAIN faster after practice, one retention lap unfinished."""
    logs = []
    for s in subjects(cfg):
        path = log_path(folder, s.id)
        meta = {"track": "thunderhill_west", "vehicle": "lc500", "driver": "human",
                "coach": s.condition, "seed": str(cfg.seed), "software_version": "test",
                "subject": str(s.id), "group": s.group, "condition": s.condition,
                "study_digest": cfg.digest(), "driver_profile": "novice"}
        pace = BASE_S * (1.0 + 0.02 * s.id)
        with LogWriter(path, meta) as log:
            for lap, phase in enumerate(cfg.phase_of_lap()):
                told = s.group == "told" and phase != "practice"
                t_ns = int((lap + 1) * 1e11)
                if told and phase == "training":
                    log.write(TOPIC_INSTRUCTION, t_ns - 1, {
                        "t": t_ns / 1e9 - 1e-9, "category": "brake", "source": "oracle",
                        "probabilities": dict.fromkeys(
                            ("brake", "accelerate", "stay_left", "stay_right", "turn"), 0.0)})
                valid = not (s.id == 0 and lap == cfg.laps - 1)
                log.write(TOPIC_LAP, t_ns, {
                    "lap": lap, "lap_time": pace * (1.0 - GAIN if told else 1.0),
                    "out_of_bounds_fraction": 0.01 * (s.id % 3), "valid": valid,
                    "phase": phase})
        logs.append(path)
    return logs


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    folder = tmp_path_factory.mktemp("synthetic")
    (folder / "s.toml").write_text(STUDY)
    cfg = load_study(folder / "s.toml")
    return cfg, folder, write_logs(cfg, folder)


def test_each_subject_is_measured_against_its_own_practice(study) -> None:
    cfg, _, logs = study
    trials = read_trials(cfg, logs)
    practice = trials.phase == "practice"
    np.testing.assert_allclose(trials.lap_time[:, practice], 1.0)
    told = trials.group == "told"
    np.testing.assert_allclose(trials.lap_time[told][:, ~practice & np.isfinite(
        trials.lap_time[told]).all(axis=0)], 1.0 - GAIN)
    assert np.isnan(trials.lap_time[trials.subject == 0, -1]).all()  # unfinished: missing
    assert all(c == {"brake": 3} for c, g in zip(trials.instructions, trials.group)
               if g == "told")


def test_the_report_compares_the_groups_per_phase_and_writes_every_file(study) -> None:
    cfg, folder, logs = study
    md, results = write_report(cfg, read_trials(cfg, logs), folder / "report",
                               software_version(), 12.0)
    training = results[("told", "lap_time", "training")]
    assert training.difference == pytest.approx(-GAIN, abs=1e-9)
    assert training.ci_high < 0 and training.permutation_p < 0.05
    assert results[("told", "lap_time", "practice")].difference == pytest.approx(0.0, abs=1e-12)
    text = md.read_text()
    for phase in ("practice", "training", "retention"):
        assert phase in text
    assert (folder / "report" / "report.html").stat().st_size > 1000
    for name in FIGURES.values():
        assert (folder / "report" / name).read_bytes()[:4] == b"\x89PNG"
    assert sorted(p.name for p in (folder / "report").iterdir() if p.name.startswith("."))\
        == []  # nothing half-written left beside them


def test_a_log_of_another_study_is_named(study, tmp_path: Path) -> None:
    cfg, _, logs = study
    (tmp_path / "s.toml").write_text(STUDY.replace("seed = 3", "seed = 4"))
    other = load_study(tmp_path / "s.toml")
    with pytest.raises(StudyError, match="study_digest .* is another study's"):
        read_trials(other, logs)
