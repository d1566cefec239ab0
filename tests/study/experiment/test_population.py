"""Population runs: sampled students driven over processes, each logged with its profile, the
summary read back from those logs, a finished run kept, another run's folder refused."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from drivers.profiles import sample_population
from sim.logs.reader import read_log
from study.cli import main
from study.analysis.population_summary import LapTable, histogram_lines, practice_curve
from study.experiment.population import PopulationError


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("population")
    rc = main(["population", "--students", "2", "--laps", "2", "--seed", "5", "--workers", "2",
               "--out", str(out)])
    return out, rc


@pytest.mark.slow
def test_each_student_is_logged_with_its_profile_and_the_summary_reads_the_logs(run) -> None:
    out, rc = run
    assert rc == 0
    names = [p.name for p in sample_population(2, 5)]
    logged = {}
    for i, name in enumerate(names):
        log = read_log(out / "logs" / f"student_{i:03d}.mcap")
        assert log.metadata["driver_profile"] == name and log.metadata["student"] == str(i)
        assert json.loads(log.metadata["profile"])["name"] == name
        assert log.metadata["coach"] == "none"
        laps = log.topics["/lap"]
        logged[name] = list(zip(laps["lap"].tolist(), laps["lap_time"].tolist()))
        assert [k for k, _ in logged[name]] == [0, 1]
    with open(out / "laps.csv", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4
    for row in rows:
        lap, t = int(row["lap"]), float(row["lap_time_s"])
        assert abs(dict(logged[row["student"]])[lap] - t) < 1e-3
        assert abs(float(row["over_reference_pct"]) - 100 * (t / 91.79 - 1)) < 0.05
    md = (out / "population.md").read_text()
    assert "## Practice curve" in md and "Too few flying laps" in md and "%  #" in md
    assert (out / "laps.png").stat().st_size > 10_000


@pytest.mark.slow
def test_a_finished_run_is_kept_and_another_runs_folder_refused(run, capsys) -> None:
    out, _ = run
    before = {p.name: p.stat().st_mtime_ns for p in (out / "logs").iterdir()}
    assert main(["population", "--students", "2", "--laps", "2", "--seed", "5",
                 "--out", str(out)]) == 0  # nothing is driven again
    assert {p.name: p.stat().st_mtime_ns for p in (out / "logs").iterdir()} == before
    config = (out / "population.json").read_text()
    capsys.readouterr()
    assert main(["population", "--students", "2", "--laps", "2", "--seed", "6",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "population.json" in err and "another population run" in err and "\n" not in err
    assert (out / "population.json").read_text() == config


@pytest.fixture(scope="module")
def three_laps(tmp_path_factory):
    """Two students uncoached for three laps: two flying laps each to compare (over one, as few
    as four stay_left were said, too few to judge the way the line moved)."""
    out = tmp_path_factory.mktemp("population3")
    assert main(["population", "--students", "2", "--laps", "3", "--seed", "5", "--workers",
                 "2", "--out", str(out)]) == 0
    return out


@pytest.mark.slow
def test_coached_against_uncoached_the_instructions_move_the_student_their_way(
        three_laps) -> None:
    """The same students and seed, coached by the oracle: the summary, read from both runs'
    logs, says what each instruction changed, at once and the next lap; the next lap, after
    stay_left the line is further left, after stay_right further right: pooled, each move
    signed by the way its word asked, by the median move and by the share of words after which
    it moved that way.

    Not at once: a lateral word heard in the braking zone of the corner it is about moves the
    student's line from the apex on (it drives the corner as it began it, ``drivers.human``,
    0d1dced), often past the stretch the column measures (20 to 150 m on), and what it does move
    at once it eases in. On
    this machine (AMD EPYC, 2026-12-24) the pooled move at once came out -0.01 m, 49% of 39
    words the way asked, at 028516c as at 7ba65f1 (the same to the digit), where the machine of
    2026-12-22 had it above 0: a coin toss, not a check. The move at once is tested against the
    same drive without the word on one student in tests/drivers/test_human.py
    (``test_stay_left_moves_its_line_left_and_brake_makes_it_brake_earlier``, 0.12 m or more).

    The direction, not a size: a student moves by its own uncertainty, which practice and
    earlier words have narrowed (an intermediate's step is a few centimetres by the third lap),
    and each lap's move is measured against its own lap before, which its exploration varies by
    about as much. At 3bc1ac6's students, 2 students x 3 laps moved +0.06 and -0.06 m at once,
    4 students +0.00 (52% left) and -0.04 m: a bar of 0.05 m was met by chance. The size of a
    move against the same drive without the word is tested on one student in
    tests/drivers/test_human.py."""
    out = three_laps
    coached = out.parent / "coached"
    assert main(["population", "--students", "2", "--laps", "3", "--seed", "5", "--coach",
                 "oracle", "--against", str(out), "--out", str(coached)]) == 0
    md = (coached / "population.md").read_text()
    assert "## Against the uncoached run" in md
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
            for line in md.split("## Against the uncoached run")[1].splitlines()
            if line.startswith("| ") and "---" not in line}
    left, right = rows["stay_left"], rows["stay_right"]
    assert int(left[0]) >= 5 and int(right[0]) >= 5
    pooled = rows["stay_left/right, their way"]
    assert int(pooled[0]) == int(left[0]) + int(right[0])
    # columns: offset move at once, its share the way asked, the same the next lap
    assert np.isfinite(float(pooled[1])) and 0.0 <= float(pooled[2].rstrip("%")) <= 100.0
    assert float(pooled[3]) > 0.0 and float(pooled[4].rstrip("%")) > 50.0
    assert "coached - uncoached" in md


@pytest.mark.parametrize("seed, coach, message", [("6", "none", "seed is 5"),
                                                  ("5", "oracle", "coach is 'oracle'")])
def test_a_run_to_compare_with_that_is_not_the_same_uncoached_population_is_named(
        tmp_path, capsys, seed, coach, message) -> None:
    from dataclasses import asdict

    from study.experiment.population import PopulationConfig

    against = tmp_path / "against"
    against.mkdir()
    # what the uncoached run of two students, two laps, seed 5 holds
    config = asdict(PopulationConfig(students=2, laps=2, seed=5))
    (against / "population.json").write_text(json.dumps({**config, "coach": coach}))
    assert main(["population", "--students", "2", "--laps", "2", "--seed", seed,
                 "--coach", "oracle", "--against", str(against),
                 "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "population.json" in err and "\n" not in err
    assert not (tmp_path / "p").exists()


@pytest.mark.parametrize("args, field", [(["--students", "0"], "students"),
                                         (["--laps", "1"], "laps"),
                                         (["--coach", "shouty"], "coach")])
def test_bad_configuration_is_one_line_before_anything_runs(tmp_path: Path, capsys, args,
                                                            field) -> None:
    assert main(["population", "--out", str(tmp_path / "p"), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert field in err and "\n" not in err
    assert not (tmp_path / "p").exists()


def test_the_practice_curve_fits_a_known_curve() -> None:
    rng = np.random.default_rng(0)
    students, laps = [], []
    for k, base in enumerate((100.0, 110.0, 105.0)):
        for lap in range(1, 13):
            students.append(f"s{k}")
            laps.append((lap, base * (0.95 + 0.08 * np.exp(-(lap - 1) / 3.0))
                         * (1 + 0.004 * rng.standard_normal())))
    lap, t = np.array(laps).T
    table = LapTable(np.array(students, dtype=object), lap.astype(int), t,
                     np.zeros(t.size), np.ones(t.size, dtype=bool))
    curve = practice_curve(table)
    assert 2.0 < curve.tau_laps < 4.5
    assert 0.25 < curve.noise_pct < 0.6
    assert curve.improved_share == 1.0 and curve.spearman_rho < -0.5
    assert "(none)" in "\n".join(histogram_lines(np.array([5.0, 6.0, 30.0])))
    with pytest.raises(PopulationError, match="too few"):
        practice_curve(LapTable(*(a[:3] for a in (table.student, table.lap, t, t * 0,
                                                   table.valid))))


def test_a_folder_is_claimed_before_anything_is_driven(tmp_path: Path) -> None:
    from dataclasses import replace

    from study.experiment.population import PopulationConfig, prepare

    cfg = PopulationConfig(students=2, laps=2, seed=5)
    assert prepare(cfg, tmp_path) is False  # claimed, nothing driven yet
    assert json.loads((tmp_path / "population.json").read_text())["seed"] == 5
    assert prepare(cfg, tmp_path) is False  # the same run: resumed
    with pytest.raises(PopulationError, match="holds another population run"):
        prepare(replace(cfg, seed=6), tmp_path)
