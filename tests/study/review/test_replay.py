"""A log made ready to replay, checked against the log it came from: laps and their clocks, telemetry by distance, the ghost's placement, the time delta, the coach's instructions, and bad logs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim.logs.reader import read_log
from sim.logs.schema import TOPIC_CONTROLS, TOPIC_INSTRUCTION, TOPIC_LAP, TOPIC_STATE
from sim.logs.writer import LogWriter
from study.cli import main
from study.review.replay import ReplayError, load_session, reference_clock, time_delta
from study.experiment.runner import log_path
from study.experiment.protocol import subjects
from tests.sim.logs.test_recording import METADATA


@pytest.fixture(scope="module")
def logs(tiny):
    cfg, out = tiny
    by_condition = {s.condition: log_path(out, s.id) for s in subjects(cfg)}
    return by_condition["placebo"], by_condition["none"]


@pytest.fixture(scope="module")
def coached(logs):
    return load_session(logs[0]), read_log(logs[0])


@pytest.mark.slow
def test_laps_are_the_logs_laps_and_their_clocks_end_at_the_lap_time(coached) -> None:
    session, log = coached
    laps = log.topics[TOPIC_LAP]
    finished = [lap for lap in session.laps if lap.finished]
    assert [lap.lap for lap in finished] == laps["lap"].tolist() == [0, 1, 2, 3]
    np.testing.assert_allclose([lap.lap_time_s for lap in finished], laps["lap_time"])
    assert [lap.phase for lap in finished] == ["practice", "practice", "training",
                                               "retention"]
    lap_column = log.topics[TOPIC_STATE]["lap"]
    for lap in finished:
        assert (lap_column[lap.first_row:lap.end_row] == lap.lap).all()
        # the last state of a lap is within a 50 Hz step of its logged time
        assert abs(session.lap_clock(lap)[-1] - lap.lap_time_s) <= 0.021
    # consecutive laps start where the one before ended
    for before, after in zip(finished, finished[1:]):
        assert after.start_t_s == pytest.approx(before.start_t_s + before.lap_time_s, abs=0.021)


@pytest.mark.slow
def test_telemetry_by_distance_follows_the_states_and_ends_at_the_lap_time(coached) -> None:
    session, log = coached
    lap = session.lap(1)
    tel = session.telemetry(lap, ds_m=2.0)
    assert tel.s_m[-1] > session.track.length_m - 4.0 and np.all(np.diff(tel.s_m) == 2.0)
    assert np.all(np.diff(tel.t_s) >= 0.0)
    assert tel.t_s[-1] == pytest.approx(lap.lap_time_s, abs=0.1)
    states, controls = log.topics[TOPIC_STATE], log.topics[TOPIC_CONTROLS]
    rows = slice(lap.first_row, lap.end_row)
    # at each station the channels are those of the states around the instant it was reached
    for k in range(10, len(tel.s_m), 97):
        row = lap.first_row + int(np.searchsorted(np.maximum.accumulate(states["s"][rows]),
                                                  tel.s_m[k]))
        near = slice(row - 1, row + 1)
        assert states["speed"][near].min() - 1e-9 <= tel.speed_mps[k] <= \
            states["speed"][near].max() + 1e-9
        assert controls["throttle"][near].min() - 1e-9 <= tel.throttle[k] <= \
            controls["throttle"][near].max() + 1e-9


@pytest.mark.slow
def test_the_time_delta_to_the_plan_ends_at_the_difference_of_lap_times(coached) -> None:
    session, _ = coached
    line = session.raceline
    assert line is not None
    lap = session.lap(1)
    tel = session.telemetry(lap)
    delta = time_delta(tel, tel.s_m, reference_clock(line, tel.s_m))
    assert delta[0] == pytest.approx(0.0, abs=0.05)
    assert delta[-1] == pytest.approx(lap.lap_time_s - line.lap_time_s, abs=0.15)
    assert np.all(np.abs(time_delta(tel, tel.s_m, tel.t_s)) == 0.0)


@pytest.mark.slow
def test_a_ghost_is_placed_at_the_same_distance_along_the_lap(logs, coached) -> None:
    session, _ = coached
    ghost = load_session(logs[1])
    lap = ghost.lap(1)
    for station in (50.0, 700.0, 1500.0, 2400.0):
        position, wxyz, clock = ghost.pose_at_station(lap, station)
        s, n = session.track.project(position[None, :2], np.array([station]))
        assert s[0] == pytest.approx(station, abs=1.0)
        assert abs(n[0]) < 8.0
        assert np.linalg.norm(wxyz) == pytest.approx(1.0)
        assert 0.0 < clock < lap.lap_time_s


@pytest.mark.slow
def test_instructions_are_placed_where_and_when_they_were_spoken(coached) -> None:
    session, log = coached
    said = log.topics[TOPIC_INSTRUCTION]
    ins = session.instructions
    assert ins.category.tolist() == said["category"].tolist()
    assert set(ins.source) == {"placebo"}
    t = session.states["t"]
    assert np.all(t[ins.row] <= ins.t_s + 1e-9) and np.all(ins.t_s - t[ins.row] < 0.021)
    # the placebo speaks only in the training lap, and gives no probabilities (it logs zeros)
    assert len(session.instructions_in(session.lap(2))) == len(ins.t_s) >= 5
    assert len(session.instructions_in(session.lap(0))) == 0
    assert len(session.instructions_in(session.lap(1))) == 0
    assert np.all(said["probabilities.brake"] == 0.0) and np.isnan(ins.probability).all()


def test_a_log_without_its_track_is_a_one_line_error(tmp_path: Path) -> None:
    path = tmp_path / "bare.mcap"
    with LogWriter(path, METADATA) as log:
        for i in range(5):
            log.write(TOPIC_STATE, i * 20_000_000, {
                "t": i * 0.02, "x": 0.0, "y": 0.0, "z": 0.5, "roll": 0.0, "pitch": 0.0,
                "yaw": 0.0, "vx": 1.0, "vy": 0.0, "yaw_rate": 0.0, "ax": 0.0, "ay": 0.0,
                "speed": 1.0, "s": 0.02 * i, "n": 0.0, "lap": 0, "wheels_off": 0})
    with pytest.raises(ReplayError) as caught:
        load_session(path)
    assert str(caught.value) == f"{path}: attachment track.csv: missing (a log carries its track)"


@pytest.mark.parametrize("kind", ["missing", "text", "directory"])
def test_view_refuses_what_is_not_a_log_in_one_line(tmp_path: Path, capsys, kind: str) -> None:
    path = tmp_path / "x.mcap"
    if kind == "text":
        path.write_text("not a log\n")
    elif kind == "directory":
        path.mkdir()
    assert main(["view", str(path), "--port", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"trackcoach: error: {path}: ") and "\n" not in err


def test_an_old_json_log_replays_as_its_protobuf_twin(short_logs, tmp_path) -> None:
    """A study's logs are protobuf in their high-rate topics; a log of before, all JSON, gives
    the replay the same states, controls, laps and instructions."""
    from sim.logs.convert import convert_log

    new = short_logs[0]
    assert read_log(new, topics=[TOPIC_STATE]).encodings[TOPIC_STATE] == "protobuf"
    old = tmp_path / "old.mcap"
    convert_log(new, old, "json")
    a, b = load_session(new), load_session(old)
    assert len(a.states["t"]) > 400
    for got, want in ((a.states, b.states), (a.controls, b.controls)):
        assert got.keys() == want.keys()
        for name in got:
            np.testing.assert_array_equal(got[name], want[name], err_msg=name)
    assert repr(a.laps) == repr(b.laps)  # NaN where a lap has no fraction: by its repr
    np.testing.assert_array_equal(a.instructions.t_s, b.instructions.t_s)
    assert a.metadata == b.metadata
