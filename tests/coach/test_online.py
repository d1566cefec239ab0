"""The online coach sees what the offline windows hold: the window and local map it builds in the
loop equal those cut from the session's own log at the same time."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from coach.features import HISTORY_FEATURES
from coach.model import CoachNet, ModelConfig, Normaliser
from coach.online import Coach, ModelTeacher
from coach.checkpoint import Checkpoint
from coach.speaking import BAR_LIMITS, SpeakingSettings
from tracks.racing_line import read_raceline_csv, shipped_path
from drivers.scripted import PathFollower
from sim.driver import Driver
from sim.logs.reader import read_log
from sim.run import drive
from sim.world import build_world
from coach.windows import cut_windows
from tracks.catalog import load_track
from vehicles.params import load_vehicle


class _Watched(Driver):
    """A path follower with the coach watching it; keeps every window the coach built."""

    def __init__(self, follower, teacher) -> None:
        self.follower, self.teacher, self.name = follower, teacher, "path_follower"
        self.windows: dict[float, tuple] = {}

    def act(self, obs):
        u = self.follower.act(obs)
        self.teacher.watch(obs, u.throttle, u.brake)
        if self.teacher.last_window is not None:
            t, h, p = self.teacher.last_window
            self.windows[round(t, 3)] = (h, p)
        return u


def test_the_online_window_is_the_logged_one(tmp_path) -> None:
    track, params = load_track("thunderhill_west"), load_vehicle()
    line = read_raceline_csv(shipped_path(track.name, params.name))
    k = len(HISTORY_FEATURES)
    ckpt = Checkpoint(CoachNet(ModelConfig()).eval(),
                      Normaliser(np.zeros(k), np.ones(k), np.zeros(4), np.ones(4), 50.0, 30.0, 10.0), 0.5, {},
                      np.ones(5))
    teacher = ModelTeacher(Coach(ckpt, n_cars=1), track, line)
    driver = _Watched(PathFollower(track, speed_mps=30.0, lateral_g=0.6,
                                   wheelbase_m=params.chassis.wheelbase_m), teacher)
    log_path = tmp_path / "watched.mcap"
    drive(build_world(track, params), driver, 12.0, log_paths=[log_path])
    windows = cut_windows(read_log(log_path), track, line, stride_s=1.0)
    compared = 0
    for i, t0 in enumerate(windows.t0_s):
        online = driver.windows.get(round(float(t0), 3))
        if online is None:
            continue
        h, p = online
        np.testing.assert_allclose(h[0], windows.history[i], atol=1e-6)
        np.testing.assert_allclose(p[0], windows.map[i], atol=1e-6)
        compared += 1
    assert compared >= 3


class _Heard(Driver):
    """A path follower with the coach watching it, seen as ``seen`` makes its state (None: as
    it is); keeps what the coach said."""

    def __init__(self, follower, teacher, seen=None) -> None:
        self.follower, self.teacher, self.seen, self.name = follower, teacher, seen, \
            "path_follower"
        self.said = []

    def act(self, obs):
        u = self.follower.act(obs)
        if self.seen is not None:
            obs = type(obs)(self.seen(obs.state), obs.position)
        self.said += self.teacher.watch(obs, u.throttle, u.brake)
        return u


def _sliding(state):
    """Its lateral speed a fifth of its forward: a slide."""
    return dataclasses.replace(state, vy=0.2 * np.abs(state.vx))


def _at_limit(state):
    """Turning at the yaw rate that pulls 0.95 g sideways at its speed: at its limit."""
    return dataclasses.replace(state, yaw_rate=0.95 * 9.81 / np.maximum(state.vx, 1.0))


@pytest.mark.parametrize("seen", [_sliding, _at_limit], ids=["slides", "is_at_its_limit"])
def test_the_model_says_nothing_to_a_car_that(seen) -> None:
    track, params = load_track("thunderhill_west"), load_vehicle()
    line = read_raceline_csv(shipped_path(track.name, params.name))
    k = len(HISTORY_FEATURES)
    norm = Normaliser(np.zeros(k), np.ones(k), np.zeros(4), np.ones(4), 50.0, 30.0, 10.0)
    said = {}
    for changed in (False, True):
        # its bar at the lowest: it speaks whenever its minimum gap allows
        teacher = ModelTeacher(Coach(Checkpoint(CoachNet(ModelConfig()).eval(), norm, 0.5, {},
                                                np.ones(5)),
                                     n_cars=1, speaking=SpeakingSettings(start_bar=BAR_LIMITS[0])),
                               track, line)
        driver = _Heard(PathFollower(track, speed_mps=30.0, lateral_g=0.6,
                                     wheelbase_m=params.chassis.wheelbase_m), teacher,
                        seen if changed else None)
        drive(build_world(track, params), driver, 10.0)
        said[changed] = len(driver.said)
    assert said[False] >= 1 and said[True] == 0
