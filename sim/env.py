"""One car as a dm_env environment: reset, step with [steer, throttle, brake], TimeStep observations.

The environment is a batch of one (``Cars`` with n = 1), so its trajectory is the same as that
car's row in any batch. One environment step is one control period (50 Hz by default). The
episode ends when the car's run diverges (discount 0) or after ``laps`` laps or ``time_limit_s``
(a truncation, discount 1).
"""

from __future__ import annotations

import dm_env
import numpy as np
from dm_env import specs

from sim.cars import Cars, Controls
from sim.laps import LapTimer
from sim.world import World

OBSERVATION_FIELDS = ("x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "yaw_rate", "speed",
                      "steer", "engine_rpm")


class CarEnv(dm_env.Environment):
    """The world's vehicle driven through dm_env's interface.

    Observation: a dict of scalars (``OBSERVATION_FIELDS`` plus ``s``, ``n``, ``lap``,
    ``wheels_off``, ``gear``) and ``wheel_load`` [4]. Reward: metres of progress along the lap in
    the step (a neutral default; studies score laps from the logs).
    """

    def __init__(self, world: World, time_limit_s: float = 600.0, laps: int | None = None) -> None:
        self.world = world
        self.cars = Cars(world, 1)
        self.time_limit_s = time_limit_s
        self.laps = laps
        steer = world.params.steering.max_angle_rad
        self._action_spec = specs.BoundedArray((3,), np.float64, [-steer, 0.0, 0.0],
                                               [steer, 1.0, 1.0], name="steer_throttle_brake")
        self._timer = LapTimer(world.track, 1)
        self._distance = 0.0
        self._done = True

    def action_spec(self) -> specs.BoundedArray:
        return self._action_spec

    def observation_spec(self) -> dict[str, specs.Array]:
        spec = {k: specs.Array((), np.float64, name=k) for k in OBSERVATION_FIELDS + ("s", "n")}
        spec.update(lap=specs.Array((), np.int64, name="lap"),
                    wheels_off=specs.Array((), np.int64, name="wheels_off"),
                    gear=specs.Array((), np.int64, name="gear"),
                    wheel_load=specs.Array((4,), np.float64, name="wheel_load"))
        return spec

    def _observe(self):
        state = self.cars.state()
        pos, events = self._timer.update(state.t, np.column_stack([state.x, state.y]),
                                         state.patch_xy, state.valid)
        obs = {k: float(getattr(state, k)[0]) for k in OBSERVATION_FIELDS}
        obs.update(s=float(pos.s[0]), n=float(pos.n[0]), lap=int(pos.lap[0]),
                   wheels_off=int(pos.wheels_off[0]), gear=int(state.gear[0]),
                   wheel_load=state.wheel_load_n[0].copy())
        return obs, state, pos, events

    def reset(self, qpos: np.ndarray | None = None, speed_mps: float = 0.0) -> dm_env.TimeStep:
        self.cars.reset(qpos, speed_mps)
        self._timer = LapTimer(self.world.track, 1)
        obs, _, pos, _ = self._observe()
        self._distance = float(pos.distance[0])
        self._done = False
        self.lap_events = []
        return dm_env.restart(obs)

    def step(self, action) -> dm_env.TimeStep:
        if self._done:
            return self.reset()
        a = np.asarray(action, dtype=float).reshape(3)
        lo, hi = self._action_spec.minimum, self._action_spec.maximum
        a = np.clip(a, lo, hi)
        self.cars.set_controls(Controls(a[:1].copy(), a[1:2].copy(), a[2:3].copy()))
        self.cars.step()
        obs, state, pos, events = self._observe()
        self.lap_events += events
        reward = float(pos.distance[0]) - self._distance
        self._distance = float(pos.distance[0])
        if not state.valid[0]:
            self._done = True
            return dm_env.termination(reward, obs)
        out_of_time = state.t[0] >= self.time_limit_s - 1e-9
        if out_of_time or (self.laps is not None and pos.lap[0] >= self.laps):
            self._done = True
            return dm_env.truncation(reward, obs)
        return dm_env.transition(reward, obs)
