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


def test_the_report_counts_the_laps_not_finished_and_the_runs_that_diverged(
        tmp_path: Path) -> None:
    (tmp_path / "s.toml").write_text(STUDY)
    cfg = load_study(tmp_path / "s.toml")
    logs = write_logs(cfg, tmp_path)  # subject 0's last lap: invalid (its run diverged)
    # subject 1's log cut short after practice, every lap in it valid
    cut = next(s for s in subjects(cfg) if s.id == 1)
    meta = {"track": "thunderhill_west", "vehicle": "lc500", "driver": "human",
            "coach": cut.condition, "seed": str(cfg.seed), "software_version": "test",
            "subject": "1", "group": cut.group, "condition": cut.condition,
            "study_digest": cfg.digest(), "driver_profile": "novice"}
    with LogWriter(log_path(tmp_path, 1), meta) as log:
        for lap in range(cfg.practice):
            log.write(TOPIC_LAP, int((lap + 1) * 1e11), {
                "lap": lap, "lap_time": BASE_S, "out_of_bounds_fraction": 0.0, "valid": True,
                "phase": "practice"})
    trials = read_trials(cfg, logs)
    assert list(trials.subject[trials.diverged]) == [0]
    md, _ = write_report(cfg, trials, tmp_path / "report", software_version())
    table = md.read_text().split("## Laps not finished")[1].split("\n\n")[1]
    rows = {r.split("|")[1].strip(): [c.strip() for c in r.split("|")[2:-1]]
            for r in table.splitlines()[2:]}
    first, second = (next(s.group for s in subjects(cfg) if s.id == i) for i in (0, 1))
    laps = str(4 * cfg.laps)
    if first == second:
        assert rows[first] == [laps, str(1 + cfg.laps - cfg.practice), "1",
                               str(cfg.laps - cfg.practice)]
    else:
        assert rows[first] == [laps, "1", "1", "0"]
        assert rows[second] == [laps, str(cfg.laps - cfg.practice), "0",
                                str(cfg.laps - cfg.practice)]


def test_a_log_of_another_study_is_named(study, tmp_path: Path) -> None:
    cfg, _, logs = study
    (tmp_path / "s.toml").write_text(STUDY.replace("seed = 3", "seed = 4"))
    other = load_study(tmp_path / "s.toml")
    with pytest.raises(StudyError, match="study_digest .* is another study's"):
        read_trials(other, logs)


PAIRED = """name = "twins"
design = "paired"
seed = 3
subjects = 8
[phases]
practice = 2
training = 6
retention = 2

[[groups]]
name = "none"
condition = "none"

[[groups]]
name = "told"
condition = "oracle"

[[groups]]
name = "reversed"
condition = "mirror"
"""


def _paired_lap_s(subject: int, group: str, phase: str, lap: int) -> float:
    """Each subject's own pace (its number: 1% a number slower), its noise lap by lap the same
    under every condition (the twins' seeds); the told subjects gain 1% plus 0.5% per number in
    training (the slower gain more), the reversed lose 2%."""
    pace = BASE_S * (1.0 + 0.01 * subject) * (1.0 + 0.003 * np.sin(7.0 * subject + lap))
    if phase != "training":
        return pace
    return pace * {"none": 1.0, "told": 1.0 - 0.01 - 0.005 * subject, "reversed": 1.02}[group]


def _write_paired_logs(cfg, folder: Path, lap_s) -> list[Path]:
    """One log per subject and condition, as the runner writes them, its laps ``lap_s``."""
    logs = []
    for s in subjects(cfg):
        path = log_path(folder, s.id, s.group)
        meta = {"track": "thunderhill_west", "vehicle": "lc500", "driver": "human",
                "coach": s.condition, "seed": str(cfg.seed), "software_version": "test",
                "subject": str(s.id), "group": s.group, "condition": s.condition,
                "study_digest": cfg.digest(), "driver_profile": s.profile.name}
        with LogWriter(path, meta) as log:
            for lap, phase in enumerate(cfg.phase_of_lap()):
                log.write(TOPIC_LAP, int((lap + 1) * 1e11), {
                    "lap": lap, "lap_time": lap_s(s.id, s.group, phase, lap),
                    "out_of_bounds_fraction": 0.0, "valid": True, "phase": phase})
        logs.append(path)
    return logs


def test_a_paired_study_compares_each_subject_with_itself(tmp_path: Path) -> None:
    (tmp_path / "twins.toml").write_text(PAIRED)
    cfg = load_study(tmp_path / "twins.toml")
    assert cfg.paired and cfg.subjects == 8 and cfg.runs == 24
    people = subjects(cfg)
    assert [(s.id, s.group) for s in people[:3]] == [(0, "none"), (0, "told"), (0, "reversed")]
    skills = [float(s.profile.name.rsplit("_", 1)[1]) for s in people[::3]]
    assert all(k / 8 <= x <= (k + 1) / 8 for k, x in enumerate(skills))  # one a stratum
    trials = read_trials(cfg, _write_paired_logs(cfg, tmp_path, _paired_lap_s))
    assert list(trials.subject[:3]) == [0, 0, 0] and list(trials.group[:3]) == \
        ["none", "told", "reversed"]
    md, results = write_report(cfg, trials, tmp_path / "report", software_version())
    told = results[("told", "lap_time", "training")]
    # the subjects' own differences: -(1% + 0.5% x number), whatever their pace (their noise
    # is their practice's, within 0.3%)
    assert told.n == 8 and told.difference == pytest.approx(-0.01 - 0.005 * 3.5, rel=2e-3)
    assert told.ci_high < 0 and told.sign_flip_p < 0.01
    early = results[("told", "lap_time", "training 1-4")]
    assert early.difference == pytest.approx(told.difference, rel=1e-2)
    reversed_ = results[("reversed", "lap_time", "training")]
    assert reversed_.difference == pytest.approx(0.02, rel=2e-3) and reversed_.ci_low > 0
    practice = results[("told", "lap_time", "practice")]
    assert practice.difference == 0.0 and practice.sign_flip_p == 1.0
    text = md.read_text()
    assert "paired design" in text and "sign-flip p" in text and "training 1-4" in text
    from study.analysis.report import slopes

    slope = slopes(cfg, trials)["told"]
    assert slope.ci_high < 0 and slope.slope < 0  # the slower subjects gain more
    # 0.5% a number, about 1 s a number (the practice laps' noise moves each pace 0.3 s)
    assert slope.slope == pytest.approx(-0.005, rel=0.15)
    assert abs(slopes(cfg, trials)["reversed"].slope) < 0.01 * abs(slope.slope)  # alike
    # trial by trial: every training trial the told subjects' -(1% + 0.5% x number) (mean over
    # the numbers 0 to 7: -2.75%, the median of the middle two the same), the retention trials
    # nothing
    from study.analysis.report import per_trial

    each = per_trial(cfg, trials, "told")
    assert [k for k, _, _ in each] == list(range(3, 11))  # after the 2 practice trials
    for k, c, median in each:
        if k <= 8:
            assert c.difference == pytest.approx(-0.0275, rel=3e-3) and c.ci_high < 0
            assert median == pytest.approx(-0.0275, rel=1e-2)  # its noise: within 0.3%
        else:
            assert c.difference == 0.0 and median == 0.0
    assert "trial by trial" in text


ACCURACIES = PAIRED.split("[[groups]]")[0] + "".join(
    f'[[groups]]\nname = "{name}"\ncondition = "{condition}"\n{extra}\n'
    for name, condition, extra in [("none", "none", ""), ("oracle", "oracle", ""),
                                   ("oracle75", "oracle", "accuracy = 0.75"),
                                   ("oracle50", "oracle", "accuracy = 0.5"),
                                   ("random", "random", "")])


def test_the_report_orders_the_training_effect_by_accuracy(tmp_path: Path) -> None:
    """Subjects 2% faster in training per unit of the oracle's accuracy (a placebo at random
    moments: none), each with noise of its own per condition: the rank correlation is -1 and
    its interval below 0."""
    from study.analysis.report import accuracy_order

    (tmp_path / "accuracy.toml").write_text(ACCURACIES)
    cfg = load_study(tmp_path / "accuracy.toml")
    accuracy = {"none": 0.0, "oracle": 1.0, "oracle75": 0.75, "oracle50": 0.5, "random": 0.0}

    def lap_s(subject, group, phase, lap):
        pace = BASE_S * (1.0 + 0.01 * subject)
        if phase != "training":
            return pace
        noise = 0.002 * np.sin(3.0 * subject + 5.0 * len(group) + lap)
        return pace * (1.0 - 0.02 * accuracy[group] + (noise if group != "none" else 0.0))

    trials = read_trials(cfg, _write_paired_logs(cfg, tmp_path, lap_s))
    names, levels, order = accuracy_order(cfg, trials)
    assert names == ["oracle", "oracle75", "oracle50", "random"]
    assert levels == [1.0, 0.75, 0.5, 0.0]
    assert order.n == 8 and order.rho == pytest.approx(-1.0) and order.ci_high < 0
    md, _ = write_report(cfg, trials, tmp_path / "report", software_version())
    assert "The training effect ordered by accuracy" in md.read_text()


@pytest.mark.parametrize("text, named", [
    ('design = "crossover"\n[[groups]]\nname = "a"\ncondition = "none"\nsubjects = 2\n',
     "design = 'crossover': unknown design; known: between, paired"),
    ('design = "paired"\n[[groups]]\nname = "a"\ncondition = "none"\n',
     "subjects: missing"),
    ('design = "paired"\nsubjects = 4\n[[groups]]\nname = "a"\ncondition = "none"\n'
     'subjects = 2\n', "groups[0].subjects: in a paired study every subject is in every group"),
    ('subjects = 4\n[[groups]]\nname = "a"\ncondition = "none"\nsubjects = 2\n',
     "subjects: a between-subjects study gives each group its subjects"),
])
def test_a_bad_design_is_named(tmp_path: Path, text: str, named: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(StudyError) as info:
        load_study(path)
    assert str(path) in str(info.value) and named in str(info.value)


def test_offs_in_training_are_counted_by_the_time_since_the_last_word(tmp_path: Path) -> None:
    """An off is a run of samples with two or more wheels off, a new one only after a second
    with fewer; each training off is counted by how long before it the last word came, and the
    table sets beside them the share of training time within a second after a word."""
    from sim.logs.schema import REQUIRED_FIELDS, TOPIC_STATE
    from study.analysis.outcomes import _offs
    from study.analysis.offs import _off_rows

    (tmp_path / "twins.toml").write_text(PAIRED)
    cfg = load_study(tmp_path / "twins.toml")
    phases = cfg.phase_of_lap()
    first = phases.index("training")
    # 10 s a lap at 50 Hz; training's first lap from t = 10 * first
    t = np.arange(0.0, 10.0 * len(phases), 0.02)
    lap = (t // 10.0).astype(int)
    t0 = 10.0 * first
    words = np.array([t0 + 1.0, t0 + 5.0, 2.0])  # the last in practice: not a training word
    off = np.zeros(t.size, bool)
    for start, end in ((t0 + 1.5, t0 + 2.0),  # 0.5 s after a word
                       (t0 + 2.4, t0 + 2.6),  # 0.4 s on the road since: the same off
                       (t0 + 6.5, t0 + 7.0),  # 1.5 s after the second word
                       (3.0, 3.5)):  # in practice: not counted
        off |= (t >= start) & (t < end)
    path = tmp_path / "one.mcap"
    cols = {name: np.zeros(t.size) for name in REQUIRED_FIELDS[TOPIC_STATE]}
    # 100 m/s round a lap of 1000 m: an off at t0 + 1.5 s is 150 m along the lap
    # the first off goes over the right edge at 20 m/s, the second over the left at 30
    second = t >= t0 + 4.0
    cols.update(t=t, lap=lap, wheels_off=np.where(off, 2, 0),
                s=np.mod(t, 10.0) * 100.0, n=np.where(second, 5.0, -5.0),
                speed=np.where(second, 30.0, 20.0))
    meta = {"track": "thunderhill_west", "vehicle": "lc500", "driver": "human", "coach": "oracle",
            "seed": "0", "software_version": "test"}
    with LogWriter(path, meta) as log:
        log.write_many(TOPIC_STATE, np.round(t * 1e9).astype(np.int64), cols)
        for w in np.sort(words):
            log.write(TOPIC_INSTRUCTION, int(round(w * 1e9)), {
                "t": float(w), "category": "brake", "source": "oracle",
                "probabilities": dict.fromkeys(
                    ("brake", "accelerate", "stay_left", "stay_right", "turn"), 0.0)})
    since, training_s, word_s, at = _offs(path, cfg, np.sort(words))
    off_s = at["s"]
    np.testing.assert_allclose(since, [0.5, 1.5], atol=1e-6)
    np.testing.assert_allclose(off_s, [150.0, 650.0], atol=1e-6)
    np.testing.assert_allclose(at["n"], [-5.0, 5.0])
    np.testing.assert_allclose(at["speed"], [20.0, 30.0])
    # the first off's two runs of samples off the road are one off (0.5 and 0.2 s), 5 m from
    # the centre line; the one in practice belongs to none
    np.testing.assert_allclose(at["duration"], [0.7, 0.5], atol=1e-6)
    np.testing.assert_allclose(at["far"], [5.0, 5.0])
    assert training_s == pytest.approx(10.0 * cfg.training, abs=0.05)
    np.testing.assert_allclose(word_s, [t0 + 1.0, t0 + 5.0])
    trials = read_trials(cfg, _write_paired_logs(cfg, tmp_path, _paired_lap_s))
    rows = _off_rows(cfg, trials)
    assert rows[0][:4] == ["group", "offs", "offs per subject", "0 to 1 s after a word"]
    mine = np.flatnonzero(trials.group == "told")
    trials.offs[mine[0]], trials.word_s[mine[0]] = since, word_s
    trials.word_state[mine[0]] = at["word_state"]
    trials.training_s[mine] = training_s
    told = next(r for r in _off_rows(cfg, trials) if r[0] == "told")
    assert told[1:7] == ["2", _num_str(2 / mine.size), "1", "1", "0", "0"]
    # two words, each followed by a second, over the told subjects' training time
    assert told[7] == f"{100 * 2.0 / (training_s * mine.size):.0f}%"
    # by corner: the first off lies in corner 0's section, the second in corner 1's; one
    # before the first braking point belongs to the last corner (the lap is closed)
    from study.analysis.offs import _off_corner_rows
    from tracks.corners import Corners

    corners = Corners(brake_s_m=np.array([100.0, 500.0]), turn_in_s_m=np.array([150.0, 600.0]),
                      apex_s_m=np.array([200.0, 700.0]), apex_speed_mps=np.array([20.0, 25.0]),
                      direction=np.array([1.0, -1.0]), length_m=1000.0)
    for k in range(trials.subject.size):
        trials.off_s_m[k] = np.zeros(0)
    trials.off_s_m[mine[0]] = off_s
    trials.off_s_m[mine[1]] = np.array([50.0])
    rows = _off_corner_rows(cfg, trials, corners)
    assert rows[0] == ["group", "corner 0 (apex 200 m)", "corner 1 (apex 700 m)"]
    assert next(r for r in rows if r[0] == "told") == ["told", "1", "2"]
    assert next(r for r in rows if r[0] == "none") == ["none", "0", "0"]
    # which edge: corner 0 turns left, so its off over the right edge ran wide; corner 1 turns
    # right, so its off over the left edge ran wide too, and one at 50 m over the right edge
    # (corner 1's section: the lap is closed) cut its inside. Against a line at 25 m/s there,
    # 20 and 30 m/s are 0.8 and 1.2 of its speed
    from study.analysis.offs import _off_how_rows
    from tracks.racing_line import RacingLine

    stations = np.arange(0.0, 1000.0, 10.0)
    flat = np.zeros(stations.size)
    line = RacingLine(s_m=stations, x_m=flat, y_m=flat, psi_rad=flat, kappa_radpm=flat,
                      vx_mps=np.full(stations.size, 25.0), ax_mps2=flat, n_m=flat,
                      t_s=stations / 25.0, delta_rad=flat, vy_mps=flat, r_radps=flat,
                      lap_time_s=40.0)
    for k in range(trials.subject.size):
        trials.off_n_m[k] = trials.off_speed_mps[k] = np.zeros(0)
    trials.off_n_m[mine[0]], trials.off_speed_mps[mine[0]] = at["n"], at["speed"]
    trials.off_n_m[mine[1]], trials.off_speed_mps[mine[1]] = np.array([-2.0]), np.array([20.0])
    rows = _off_how_rows(cfg, trials, corners, line)
    assert rows[0][:4] == ["group", "offs", "over the outside edge", "over the inside edge"]
    assert next(r for r in rows if r[0] == "told") == ["told", "3", "2", "1", "0.80", "2"]
    assert next(r for r in rows if r[0] == "none") == ["none", "0", "0", "0", "n/a", "0"]
    # how long: the told subjects' two offs of this log and one excursion of 12 s, 30 m out
    from study.analysis.offs import _off_long_rows

    for k in range(trials.subject.size):
        trials.off_duration_s[k] = trials.off_far_m[k] = np.zeros(0)
    trials.off_duration_s[mine[0]], trials.off_far_m[mine[0]] = at["duration"], at["far"]
    trials.off_duration_s[mine[1]], trials.off_far_m[mine[1]] = np.array([12.0]), np.array([30.0])
    rows = _off_long_rows(cfg, trials)
    assert rows[0][:3] == ["group", "offs", "time off the road, s"]
    assert next(r for r in rows if r[0] == "told") == ["told", "3", "13.2", "0.7", "12.0", "1",
                                                        "91%", "30.0"]
    assert next(r for r in rows if r[0] == "none") == ["none", "0", "0.0", "n/a", "n/a", "0",
                                                        "n/a", "n/a"]
    md, _ = write_report(cfg, trials, tmp_path / "report", software_version(), corners=corners,
                         line=line)
    assert "Offs in training: how long off the road" in md.read_text()
    assert "Offs in training by corner" in md.read_text()
    assert "Offs in training: which edge, how fast" in md.read_text()
    md, _ = write_report(cfg, trials, tmp_path / "plain", software_version())
    assert "Offs in training by corner" not in md.read_text()
    assert "which edge" not in md.read_text()


def test_spins_and_the_state_each_word_was_heard_in_are_read_from_the_log(tmp_path: Path
                                                                         ) -> None:
    """A spin is a run of samples sliding over SPIN_RAD faster than SPIN_MIN_MPS, a new one
    only SPIN_APART_S after the last; each training word is filed by what the student was doing
    as it heard it (sliding, at its limit, on the brake, neither), and the table counts the
    words a spin
    followed within SPIN_AFTER_S."""
    from sim.logs.schema import REQUIRED_FIELDS, TOPIC_CONTROLS, TOPIC_STATE
    from study.analysis.outcomes import _offs
    from study.analysis.offs import _spin_rows

    (tmp_path / "twins.toml").write_text(PAIRED)
    cfg = load_study(tmp_path / "twins.toml")
    phases = cfg.phase_of_lap()
    t0 = 10.0 * phases.index("training")
    t = np.arange(0.0, 10.0 * len(phases), 0.02)
    vy = np.zeros(t.size)
    vx = np.full(t.size, 20.0)
    for start, end, slip in ((t0 + 1.0, t0 + 1.2, 0.2),  # a slide (a word in it), no spin
                             (t0 + 3.0, t0 + 4.0, 0.5),  # a spin, 2 s after the word braking
                             (t0 + 6.0, t0 + 6.5, 0.5),  # 2 s after it ended: the same spin
                             (t0 + 12.0, t0 + 12.5, 0.5),  # a new one, alone
                             (3.0, 3.5, 0.5),  # in practice: not counted
                             (10.0 * phases.index("retention") + 5.0,
                              10.0 * phases.index("retention") + 5.5, 0.5)):  # in retention
        vy[(t >= start) & (t < end)] = slip * 20.0
    # a spin at crawling speed is not one
    slow = (t >= t0 + 30.0) & (t < t0 + 31.0)
    vx[slow], vy[slow] = 5.0, 4.0
    brake = np.where((t >= t0 + 0.9) & (t < t0 + 1.5), 0.3, 0.0)  # braking in the slide too
    brake[(t >= t0 + 2.9) & (t < t0 + 3.1)] = 0.3
    # a hard turn: 0.97 g sideways (the limit is 0.9 g), 0.4 g before it
    ay = np.where((t >= t0 + 7.9) & (t < t0 + 8.1), 9.5, 0.0)
    ay[(t >= t0 + 29.0) & (t < t0 + 30.0)] = 4.0
    # heard: in practice; in the slide; braking after it; braking; at the limit; neither
    words = np.array([2.0, t0 + 1.1, t0 + 1.4, t0 + 2.95, t0 + 8.0, t0 + 29.5])
    state = {name: np.zeros(t.size) for name in REQUIRED_FIELDS[TOPIC_STATE]}
    state.update(t=t, lap=(t // 10.0).astype(int), wheels_off=np.zeros(t.size, int), vx=vx,
                 vy=vy, ay=ay, speed=np.hypot(vx, vy))
    controls = {name: np.zeros(t.size) for name in REQUIRED_FIELDS[TOPIC_CONTROLS]}
    controls.update(t=t, brake=brake, gear=np.ones(t.size, int))
    path = tmp_path / "one.mcap"
    meta = {"track": "thunderhill_west", "vehicle": "lc500", "driver": "human", "coach": "oracle",
            "seed": "0", "software_version": "test"}
    stamps = np.round(t * 1e9).astype(np.int64)
    with LogWriter(path, meta) as log:
        log.write_many(TOPIC_STATE, stamps, state)
        log.write_many(TOPIC_CONTROLS, stamps, controls)
    _, _, word_s, at = _offs(path, cfg, words)
    np.testing.assert_allclose(at["spins"], [t0 + 3.0, t0 + 12.0], atol=1e-6)
    np.testing.assert_allclose(at["spins_retention"], [10.0 * phases.index("retention") + 5.0],
                               atol=1e-6)
    np.testing.assert_allclose(word_s, words[1:])
    # in the slide (braking as well), braking (the slide over), braking, at the limit, neither
    assert at["word_state"].tolist() == [0, 2, 2, 1, 3]
    trials = read_trials(cfg, _write_paired_logs(cfg, tmp_path, _paired_lap_s))
    mine = np.flatnonzero(trials.group == "told")
    for k in range(trials.subject.size):
        trials.spins[k], trials.word_s[k] = np.zeros(0), np.zeros(0)
        trials.word_state[k] = np.zeros(0, dtype=int)
        trials.spins_retention[k] = np.zeros(0)
    trials.spins[mine[0]], trials.word_s[mine[0]] = at["spins"], word_s
    trials.spins_retention[mine[0]] = at["spins_retention"]
    trials.word_state[mine[0]] = at["word_state"]
    rows = _spin_rows(cfg, trials)
    assert rows[0][:3] == ["group", "spins", "spins per subject"]
    # the spin at t0 + 3 follows the words at t0 + 1.1 (1.9 s), t0 + 1.4 and t0 + 2.95; the one
    # at t0 + 12 follows none within 3 s (the word at t0 + 8 is 4 s before it)
    assert next(r for r in rows if r[0] == "told") == [
        "told", "2", _num_str(2 / mine.size), "1 (1)", "1 (0)", "2 (2)", "1 (0)", "1"]
    assert next(r for r in rows if r[0] == "none") == ["none", "0", _num_str(0.0), "0 (0)",
                                                       "0 (0)", "0 (0)", "0 (0)", "0"]


def _num_str(x: float) -> str:
    from study.analysis.report import _num
    return _num(x, 2)


@pytest.mark.slow
def test_a_studys_outcomes_read_the_same_from_its_logs_in_json(tiny, tmp_path) -> None:
    """A study's logs are protobuf in their high-rate topics; the same logs rewritten as the
    JSON of before give every outcome, off and spin the same, value for value."""
    import dataclasses

    from sim.logs.convert import convert_log
    from sim.logs.reader import read_log

    cfg, out = tiny
    logs = [log_path(out, s.id) for s in subjects(cfg)]
    assert {read_log(p, topics=["/vehicle/state"]).encodings["/vehicle/state"]
            for p in logs} == {"protobuf"}
    old = [tmp_path / p.name for p in logs]
    for new, before in zip(logs, old):
        convert_log(new, before, "json")
    a, b = read_trials(cfg, logs), read_trials(cfg, old)
    for item in dataclasses.fields(a):
        if item.name != "log_path":
            np.testing.assert_equal(getattr(a, item.name), getattr(b, item.name),
                                    err_msg=item.name)
