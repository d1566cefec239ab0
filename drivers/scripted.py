"""Scripted manoeuvre drivers for vehicle tests: pedal schedules, speed holding, steps and a path follower.

Each driver acts on a batch of cars at once (arrays over cars) from the simulation's observation
and returns the batch's controls. They are test instruments, not models of people: the expert and
the human proxies come later.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim.cars import Controls
from sim.driver import Driver, Observation
from tracks.geometry import Track

G_MPS2 = 9.81


def _speed_pedals(target_mps, speed_mps, gain_per_mps: float = 0.5):
    """Throttle or brake to close a speed error (a proportional hold, feed-forward free)."""
    u = gain_per_mps * (target_mps - speed_mps)
    return np.clip(u, 0.0, 1.0), np.clip(-u, 0.0, 1.0)


@dataclass
class PedalSchedule(Driver):
    """Straight ahead with throttle and brake as functions of time (steer held at zero).

    Attributes:
      throttle: time -> throttle, broadcast over cars.
      brake: time -> brake.
      steer_rad: constant road-wheel angle.
    """

    throttle: callable
    brake: callable = lambda t: 0.0 * t
    steer_rad: float = 0.0
    name: str = "pedal_schedule"

    def act(self, obs: Observation) -> Controls:
        t = obs.state.t
        n = t.size
        return Controls(np.full(n, self.steer_rad), np.broadcast_to(self.throttle(t), (n,)) * 1.0,
                        np.broadcast_to(self.brake(t), (n,)) * 1.0)


@dataclass
class BrakeFromSpeed(Driver):
    """Accelerate straight to ``entry_mps``, then brake fully with the wheel held straight.

    Attributes:
      entry_mps: speed at which the brakes go on.
      braking: [cars] True once braking has begun (a latch).
    """

    entry_mps: float
    braking: np.ndarray | None = None
    name: str = "brake_from_speed"

    def act(self, obs: Observation) -> Controls:
        v = obs.state.vx
        if self.braking is None:
            self.braking = np.zeros(v.size, dtype=bool)
        self.braking |= v >= self.entry_mps
        return Controls(np.zeros(v.size), np.where(self.braking, 0.0, 1.0),
                        np.where(self.braking, 1.0, 0.0))


@dataclass
class StepSteer(Driver):
    """Hold ``speed_mps`` straight, then step the road-wheel angle to ``steer_rad`` at ``step_t_s``.

    Attributes:
      speed_mps: speed held before and through the step (throttle only).
      steer_rad: road-wheel angle after the step.
      step_t_s: time of the step.
    """

    speed_mps: float
    steer_rad: float
    step_t_s: float
    name: str = "step_steer"

    def act(self, obs: Observation) -> Controls:
        t, v = obs.state.t, obs.state.vx
        throttle, _ = _speed_pedals(self.speed_mps, v, 0.8)
        # full throttle until near the speed; a gentle hold afterwards
        throttle = np.where(v < self.speed_mps - 3.0, 1.0, throttle)
        return Controls(np.where(t >= self.step_t_s, self.steer_rad, 0.0), throttle,
                        np.zeros(t.size))


@dataclass
class PathFollower(Driver):
    """Pure pursuit of a lateral offset from the centre line at a speed from curvature.

    The speed target is the lesser of ``speed_mps`` and the speed that keeps lateral
    acceleration at ``lateral_g`` on the tightest curvature within the braking preview; with
    ``ramp_mps2`` > 0 the speed cap instead rises with time (the skidpad's slow ramp).

    Attributes:
      track: the path (its centre line).
      speed_mps: top speed asked for.
      lateral_g: lateral acceleration the speed plan allows.
      offset_m: lateral offset of the line followed, positive left.
      lookahead_s: pure-pursuit preview time (distance = speed x time, at least 6 m).
      preview_m: distance over which curvature ahead limits the speed.
      ramp_mps2: if > 0, the speed target is ``start_mps + ramp_mps2 * t``.
      start_mps: starting speed of the ramp.
    """

    track: Track
    speed_mps: float = 20.0
    lateral_g: float = 0.6
    offset_m: float = 0.0
    lookahead_s: float = 0.6
    preview_m: float = 80.0
    ramp_mps2: float = 0.0
    start_mps: float = 0.0
    name: str = "path_follower"
    wheelbase_m: float = 2.87
    _preview: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._preview = np.linspace(0.0, self.preview_m, 17)

    def target_speed(self, obs: Observation) -> np.ndarray:
        s = obs.position.s
        kappa = np.abs(self.track.curvature(s[:, None] + self._preview[None, :]))
        v_corner = np.sqrt(self.lateral_g * G_MPS2 / np.maximum(kappa, 1e-6))
        # allow braking at 0.5 g down to each previewed corner speed
        v_allow = np.sqrt(v_corner ** 2 + 2 * 0.5 * G_MPS2 * self._preview[None, :])
        v = np.minimum(self.speed_mps, v_allow.min(axis=1))
        if self.ramp_mps2 > 0.0:
            v = np.minimum(v, self.start_mps + self.ramp_mps2 * obs.state.t)
        return v

    def act(self, obs: Observation) -> Controls:
        st = obs.state
        ahead = np.maximum(st.speed * self.lookahead_s, 6.0)
        goal = self.track.to_xy(obs.position.s + ahead, np.full(st.t.size, self.offset_m))
        dx, dy = goal[:, 0] - st.x, goal[:, 1] - st.y
        # goal in the car frame, then the pure-pursuit arc through it
        lx = np.cos(st.yaw) * dx + np.sin(st.yaw) * dy
        ly = -np.sin(st.yaw) * dx + np.cos(st.yaw) * dy
        curvature = 2.0 * ly / np.maximum(lx * lx + ly * ly, 1e-6)
        steer = np.arctan(self.wheelbase_m * curvature)
        target = self.target_speed(obs)
        throttle, brake = _speed_pedals(target, st.vx, 0.4)
        return Controls(steer, throttle, brake)
