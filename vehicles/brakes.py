"""Brake torques per wheel: pedal to torque, front/rear bias, and the anti-lock limit.

The anti-lock system watches each wheel's slip ratio: beyond the target slip it releases that
wheel's pressure in proportion to the excess, so the wheel settles near the slip of peak grip
instead of locking. It stands down below a walking pace, where a locked wheel holds the car.
"""

from __future__ import annotations

import numpy as np

from vehicles.params import Brakes

ABS_RELEASE_SLIP = 0.05  # slip beyond the target over which pressure falls to nothing
ABS_MIN_SPEED_MPS = 2.0


def brake_torque(brakes: Brakes, pedal, kappa, speed_mps) -> np.ndarray:
    """Brake torque [cars, 4] (FL FR RL RR) for pedal [cars] in 0..1 and slip ratios [cars, 4]."""
    share = np.array([brakes.front_bias, brakes.front_bias,
                      1.0 - brakes.front_bias, 1.0 - brakes.front_bias]) / 2.0
    demand = brakes.max_torque_nm * np.clip(pedal, 0.0, 1.0)[..., None] * share
    excess = np.maximum(-kappa - brakes.abs_slip, 0.0)
    release = np.clip(1.0 - excess / ABS_RELEASE_SLIP, 0.0, 1.0)
    active = (np.asarray(speed_mps) > ABS_MIN_SPEED_MPS)[..., None]
    return demand * np.where(active, release, 1.0)
