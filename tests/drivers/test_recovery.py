"""Recovery from an off: a car beside the road or spun slows, steers back at a shallow angle, rejoins and drives on (the aim and the controls on their own; the expert and a student from an off, in the simulation)."""

from __future__ import annotations

import numpy as np
import pytest

from drivers import recovery
from tracks.catalog import load_track

WHEELBASE_M, MAX_STEER_RAD = 2.87, 0.6


@pytest.fixture(scope="module")
def track():
    return load_track("thunderhill_west")


def test_the_aim_is_on_the_road_ahead_at_a_shallow_angle(track) -> None:
    s = np.array([300.0, 300.0, 300.0])
    wl, wr = track.widths(s)
    n = np.array([wl[0] + 20.0, 0.0, -wr[0] - 5.0])  # far off left, on the road, off right
    s_goal, n_goal = recovery.aim(track, s, n)
    wl_goal, wr_goal = track.widths(s_goal)
    assert np.all(n_goal <= 0.5 * wl_goal + 1e-9) and np.all(n_goal >= -0.5 * wr_goal - 1e-9)
    ahead = s_goal - s
    assert np.all(ahead >= recovery.AIM_AHEAD_M[0]) and np.all(ahead <= recovery.AIM_AHEAD_M[1])
    # the far car aims far enough ahead to come back at about the rejoin angle
    angle = np.arctan2(np.abs(n - n_goal), ahead)
    assert angle[0] == pytest.approx(recovery.REJOIN_ANGLE_RAD, abs=0.05)
    assert ahead[0] > ahead[2]


def _controls(track, s, n, yaw_offset, speed):
    s, n = np.atleast_1d(float(s)), np.atleast_1d(float(n))
    xy = track.to_xy(s, n)
    yaw = track.heading(s) + yaw_offset
    return recovery.controls(track, s, n, xy[:, 0], xy[:, 1], yaw, np.atleast_1d(speed),
                             WHEELBASE_M, MAX_STEER_RAD)


def test_a_fast_car_off_the_road_slows_and_steers_back(track) -> None:
    wl, _ = track.widths(np.array([300.0]))
    steer, throttle, brake = _controls(track, 300.0, wl[0] + 6.0, 0.0, 25.0)
    assert steer[0] < 0.0  # right, toward the road
    assert brake[0] > 0.0 and throttle[0] == 0.0 and brake[0] <= recovery.BRAKE_MAX
    steer, throttle, brake = _controls(track, 300.0, wl[0] + 6.0, 0.0, 3.0)
    assert brake[0] == 0.0 and 0.0 < throttle[0] <= recovery.THROTTLE_MAX  # a crawl


def test_a_car_facing_away_turns_at_full_lock_toward_the_road(track) -> None:
    wl, _ = track.widths(np.array([300.0]))
    # off to the left, pointing further left (away from the road): turn right, hard
    steer, _, _ = _controls(track, 300.0, wl[0] + 6.0, np.pi / 2, 5.0)
    assert steer[0] == pytest.approx(-MAX_STEER_RAD)
    # spun on the road, facing back: braking in a straight line, then full lock
    steer, throttle, brake = _controls(track, 300.0, 0.0, np.pi - 0.2, 12.0)
    assert steer[0] == 0.0 and brake[0] > 0.0 and throttle[0] == 0.0
    steer, throttle, brake = _controls(track, 300.0, 0.0, np.pi - 0.2, 3.0)
    assert abs(steer[0]) == pytest.approx(MAX_STEER_RAD) and brake[0] == 0.0


def test_a_car_sliding_backwards_brakes_fully_with_the_wheel_straight(track) -> None:
    wl, _ = track.widths(np.array([300.0]))
    for n, yaw in [(0.0, np.pi), (wl[0] + 6.0, 0.5), (0.0, 0.0)]:
        steer, throttle, brake = _controls(track, 300.0, n, yaw, -15.0)
        assert steer[0] == 0.0 and throttle[0] == 0.0 and brake[0] == recovery.SPIN_BRAKE


def test_rejoined_means_inside_the_road_and_pointing_along_it(track) -> None:
    s = np.full(4, 300.0)
    wl, _ = track.widths(s)
    yaw = track.heading(s) + np.array([0.1, 0.1, 1.0, 0.1])
    n = np.array([0.0, wl[0] - 0.5, 0.0, 0.0])
    assert list(recovery.rejoined(track, s, n, yaw)) == [True, False, False, True]


def _drive_from(track, params, driver, s_m, n_m, yaw_offset_rad, speed_mps, seconds):
    from sim.cars import Cars
    from sim.run import drive
    from sim.world import build_world

    world = build_world(track, params)
    cars = Cars(world, 1)
    cars.reset(world.pose_qpos(s_m, n_m, yaw_offset_rad), speed_mps=speed_mps)
    return drive(world, driver, seconds, cars=cars)


def _beyond_edge_m(track, s) -> np.ndarray:
    wl, wr = track.widths(s["s"][:, 0])
    n = s["n"][:, 0]
    return np.maximum(n - wl, -wr - n)


@pytest.mark.slow
@pytest.mark.parametrize("who, s0, n_beyond_m, yaw_offset_rad, speed_mps", [
    ("expert", 300.0, 12.0, 0.6, 20.0),  # beside the road, heading further away, fast
    ("expert", 300.0, 0.0, np.pi - 0.3, 12.0),  # spun on the road, facing back
    ("novice", 300.0, 12.0, 0.6, 20.0),  # a student, seeing the car a reaction time late
    ("novice", 300.0, 3.0, np.pi - 0.3, -19.0),  # spun off: still going its old way, backwards
    # off the hairpin's outside, heading straight out across the grass: where the mechanism
    # study's cars slid to the terrain's edge (40 m beyond the track then) and fell off it
    ("novice", 1030.0, -3.0, -1.2, 28.0),
])
def test_a_car_off_the_road_rejoins_and_drives_on(track, who, s0, n_beyond_m, yaw_offset_rad,
                                                  speed_mps) -> None:
    from drivers.expert import ExpertDriver
    from drivers.human import HumanDriver
    from drivers.profiles import profile
    from tracks.racing_line import read_raceline_csv, shipped_path
    from vehicles.params import load_vehicle

    params = load_vehicle()
    line = read_raceline_csv(shipped_path("thunderhill_west", "lc500"))
    wl, wr = track.widths(np.array([s0]))
    n0 = float(wl[0]) + n_beyond_m if n_beyond_m > 0 else \
        -float(wr[0]) + n_beyond_m if n_beyond_m < 0 else 0.0
    driver = ExpertDriver(track, line, params) if who == "expert" else \
        HumanDriver(track, line, params, [profile(who)])
    result = _drive_from(track, params, driver, s0, n0, yaw_offset_rad, speed_mps, 45.0)
    s = result.samples
    stats = driver.stats if who == "expert" else driver.planner_stats[0]
    assert result.valid[0] and stats.recoveries > 0
    beyond = _beyond_edge_m(track, s)
    # it does not wander off across the grass: no further out than braking in a straight line
    # at the grass's grip would carry it, heading away as it started, and one turning circle
    carried_m = speed_mps ** 2 / (2.0 * track.mu_offtrack * 9.81) * \
        max(abs(np.sin(yaw_offset_rad)), 0.2)
    circle_m = 2.0 * params.chassis.wheelbase_m / np.tan(params.steering.max_angle_rad)
    assert beyond.max() < abs(n_beyond_m) + carried_m + circle_m
    back = np.flatnonzero(s["wheels_off"][:, 0] == 0)
    assert back.size and s["t"][back[0], 0] < 25.0  # on the road again within 25 s
    # and then driving its lap again: on the road, at speed, going forward
    late = s["t"][:, 0] > s["t"][-1, 0] - 10.0
    assert s["wheels_off"][late, 0].max() < 2 and s["vx"][late, 0].min() > 10.0
    on_line = np.abs(s["n"][late, 0] - np.interp(s["s"][late, 0], line.s_m, line.n_m,
                                                  period=track.length_m))
    assert np.median(on_line) < 1.0  # its own line again
    assert s["distance"][-1, 0] > s["distance"][back[0], 0] + 150.0
