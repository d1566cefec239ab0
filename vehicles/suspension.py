"""Suspension forces at each corner: springs, dampers, anti-roll bars and bump stops.

Displacement is the wheel's travel upward relative to the body from ride height (bump
positive). The force is what the suspension pushes the wheel down (and the body up) with; at ride
height on level ground it equals the static corner load, so the car rests there.
"""

from __future__ import annotations

import numpy as np

from vehicles.params import Suspension


class SuspensionModel:
    """Per-corner rates of one vehicle type, FL FR RL RR."""

    def __init__(self, s: Suspension, track_front_m: float, track_rear_m: float,
                 static_load_n: np.ndarray) -> None:
        self.spring_npm = np.array([s.spring_front_npm] * 2 + [s.spring_rear_npm] * 2)
        self.damper_nspm = np.array([s.damper_front_nspm] * 2 + [s.damper_rear_nspm] * 2)
        # a bar of roll stiffness K resists a left-right travel difference d with K d / t^2
        self.antiroll_npm = np.array([s.antiroll_front_nmprad / track_front_m ** 2,
                                      s.antiroll_rear_nmprad / track_rear_m ** 2])
        self.travel_m = s.travel_m
        self.bump_stop_npm = s.bump_stop_npm
        self.static_load_n = np.asarray(static_load_n, dtype=float)

    def force(self, travel_m, velocity_mps) -> np.ndarray:
        """Suspension force [..., 4] for wheel travel and travel velocity [..., 4]."""
        diff = travel_m[..., 0::2] - travel_m[..., 1::2]  # left minus right, per axle
        bar = np.repeat(self.antiroll_npm * diff, 2, axis=-1) * np.array([1.0, -1.0, 1.0, -1.0])
        beyond = np.abs(travel_m) - self.travel_m
        stop = self.bump_stop_npm * np.maximum(beyond, 0.0) * np.sign(travel_m)
        return (self.static_load_n + self.spring_npm * travel_m + self.damper_nspm * velocity_mps
                + bar + stop)
