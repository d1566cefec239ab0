"""Engine, torque converter, automatic gearbox and limited-slip differential as array functions.

The engine's torque follows its full-load curve, scaled by the pedal, cut at the rev limiter and by
the top-speed limiter. Below the converter's coupling point the engine runs at a throttle-dependent
stall speed and the converter multiplies torque; once coupled, engine speed follows the rear wheels
through the gear, and the engine's inertia is felt at the wheels (the simulation adds it to the
rear spin joints as armature). Shifts follow the throttle-dependent schedule of the sport mode a
track driver selects: kickdown at full pedal to the lowest gear that stays clear of the upshift
speed; no upshift with the pedal lifted or the brake on (short of the rev limiter); and under
braking, downshifts one gear after another, as soon as the lower gear keeps the engine below the
kickdown band, so the car leaves the corner in the gear it accelerates in. A shift cuts drive
torque for the shift time. The differential splits torque evenly plus a locking torque that moves
torque to the slower wheel, bounded by the locking fraction of the input torque.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vehicles.params import VehicleParams

RPM_PER_RADPS = 30.0 / np.pi
REV_LIMIT_BAND_RPM = 150.0
SPEED_LIMIT_BAND_MPS = 1.0
GEAR_HOLD_S = 0.8  # least time in a gear after a shift (no hunting), unless the engine nears its limit
KICKDOWN_PEDAL = 0.9  # pedal beyond which the box shifts down for power
KICKDOWN_RPM_FRACTION = 0.85  # ... while the lower gear keeps the engine below this share of the upshift speed
UPSHIFT_FLOOR = 0.85  # share of the full-pedal upshift speed at which a light pedal shifts up
LIFT_PEDAL = 0.05  # throttle below this is a lift: no upshift
BRAKING_PEDAL = 0.05  # brake beyond this is braking: no upshift, downshifts for the corner exit
LSD_GAIN_NMSPRAD = 40.0  # locking torque per unit wheel-speed difference, before its bound


@dataclass
class PowertrainState:
    """Gearbox state of each car.

    Attributes:
      gear: [cars] engaged gear, 1-based.
      shift_timer_s: [cars] time left in the shift under way (drive torque is cut while it is
        positive); it runs on below zero to -GEAR_HOLD_S, the least time in a gear.
    """

    gear: np.ndarray
    shift_timer_s: np.ndarray

    @classmethod
    def initial(cls, n: int) -> PowertrainState:
        return cls(gear=np.ones(n, dtype=np.int64), shift_timer_s=np.full(n, -GEAR_HOLD_S))

    def validate(self) -> None:
        if self.gear.shape != self.shift_timer_s.shape or np.any(self.gear < 1):
            raise ValueError("powertrain state: gear and shift timer need one entry per car, gear >= 1")


@dataclass
class PowertrainOutput:
    """Drive torques and engine state.

    Attributes:
      wheel_torque_nm: [cars, 2] drive torque at the rear-left and rear-right wheels.
      engine_rpm: [cars] engine speed.
      engine_torque_nm: [cars] engine torque delivered (after pedal and limiters).
      coupled: [cars] 1 once the converter is coupled (engine inertia reaches the wheels), else 0.
      overall_ratio: [cars] gear times final drive.
    """

    wheel_torque_nm: np.ndarray
    engine_rpm: np.ndarray
    engine_torque_nm: np.ndarray
    coupled: np.ndarray
    overall_ratio: np.ndarray


class Powertrain:
    """The powertrain of one vehicle type, applied to arrays of cars."""

    def __init__(self, params: VehicleParams) -> None:
        self.engine, self.gearbox = params.engine, params.gearbox
        self.ratios = np.array((np.nan,) + self.gearbox.ratios)  # index by 1-based gear
        self.curve_rpm = np.array(self.engine.torque_curve_rpm)
        self.curve_nm = np.array(self.engine.torque_curve_nm)
        self.top_speed_mps = self.gearbox.top_speed_limit_kph / 3.6
        self.n_gears = len(self.gearbox.ratios)
        self.radius_rear_m = params.tyres.radius_rear_m
        t = params.tyres
        # the four wheels' spin inertia as mass at the road
        self.wheels_mass_kg = 2 * t.wheel_inertia_kgm2 * (1 / t.radius_front_m ** 2
                                                           + 1 / t.radius_rear_m ** 2)

    def rotating_mass_kg(self, gear, coupled) -> np.ndarray:
        """The spinning parts' inertia as mass at the road: the four wheels, and the engine
        through ``gear`` when the converter is ``coupled`` (1) or not (0)."""
        engine = 2.0 * self.reflected_inertia_kgm2(gear, coupled) / self.radius_rear_m ** 2
        return self.wheels_mass_kg + engine

    def full_pedal(self, speed_mps) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """At full pedal and ``speed_mps`` (rear wheels rolling without slip), accelerating:
        (drive force at the rear tyres in N, the gear the schedule holds, the rotating parts'
        inertia as mass at the road in kg: wheels, and the engine once the converter couples).

        The gear is the lowest that keeps the engine below the full-pedal upshift speed; below
        the converter's stall speed the converter multiplies torque. Shifts, and the torque
        the rotating parts take, are the caller's to count (the force is what the axle gets).
        """
        gb = self.gearbox
        speed = np.asarray(speed_mps, dtype=float)
        wheel_rpm = np.maximum(speed, 0.0) / self.radius_rear_m * RPM_PER_RADPS
        locked = np.multiply.outer(wheel_rpm, self.ratios[1:] * gb.final_drive)  # [..., gears]
        fits = locked <= gb.upshift_rpm
        gear = np.where(fits.any(axis=-1), np.argmax(fits, axis=-1) + 1, self.n_gears)
        ratio = self.ratios[gear] * gb.final_drive
        locked_rpm = wheel_rpm * ratio
        rpm = np.maximum(locked_rpm, gb.converter_stall_rpm)
        converter = 1.0 + (gb.converter_torque_ratio - 1.0) * np.clip(
            1.0 - locked_rpm / gb.converter_stall_rpm, 0.0, 1.0)
        limiter = np.clip((self.top_speed_mps - speed) / SPEED_LIMIT_BAND_MPS, 0.0, 1.0)
        torque = np.interp(rpm, self.curve_rpm, self.curve_nm) * limiter
        force = torque * converter * ratio * gb.efficiency / self.radius_rear_m
        coupled = locked_rpm >= gb.converter_stall_rpm
        return force, gear, self.rotating_mass_kg(gear, coupled)

    def reflected_inertia_kgm2(self, gear, coupled) -> np.ndarray:
        """Engine inertia seen at each rear wheel (half each) in ``gear`` when coupled."""
        g = self.ratios[gear] * self.gearbox.final_drive
        return 0.5 * self.engine.inertia_kgm2 * g * g * coupled

    def _shift(self, state: PowertrainState, wheel_rpm, throttle, brake, dt_s):
        gb = self.gearbox
        gear = state.gear
        # the timer runs from the shift time (torque cut while positive) down to -GEAR_HOLD_S
        timer = np.maximum(state.shift_timer_s - dt_s, -GEAR_HOLD_S)
        rpm = wheel_rpm * self.ratios[gear] * gb.final_drive
        near_limit = rpm > 0.97 * self.engine.rev_limit_rpm
        ready = (timer <= -GEAR_HOLD_S) | ((timer <= 0.0) & near_limit)
        pedal = np.clip(throttle, 0.0, 1.0)
        braking = np.clip(brake, 0.0, 1.0) > BRAKING_PEDAL
        up_rpm = gb.upshift_rpm * (UPSHIFT_FLOOR + (1.0 - UPSHIFT_FLOOR) * pedal)
        down_rpm = gb.downshift_rpm * (0.4 + 0.6 * pedal)
        # lifting or braking keeps the gear (a lift-off upshift would leave the car a gear or
        # more too high at the corner's exit), unless the engine nears its limiter
        may_up = ~(braking | (pedal < LIFT_PEDAL)) | near_limit
        up = ready & may_up & (rpm > up_rpm) & (gear < self.n_gears)
        lower = np.maximum(gear - 1, 1)
        rpm_lower = wheel_rpm * self.ratios[lower] * gb.final_drive
        lugging = (rpm < down_rpm) & (rpm_lower < 0.92 * up_rpm)
        kickdown = (pedal > KICKDOWN_PEDAL) & (rpm_lower < KICKDOWN_RPM_FRACTION * up_rpm)
        # under braking the box steps down as soon as each shift is done, without the hold
        exit_rpm = KICKDOWN_RPM_FRACTION * gb.upshift_rpm
        braking_down = braking & (timer <= 0.0) & (rpm_lower < exit_rpm)
        down = ~up & (gear > 1) & ((ready & (lugging | kickdown)) | braking_down)
        new_gear = gear + up.astype(np.int64) - down.astype(np.int64)
        timer = np.where(up | down, gb.shift_time_s, timer)
        return PowertrainState(gear=new_gear, shift_timer_s=timer)

    def step(self, state: PowertrainState, throttle, rear_omega_radps, speed_mps, dt_s: float,
             torque_scale=1.0, brake=0.0):
        """One step: returns (new state, output). ``rear_omega_radps`` is [cars, 2]; ``brake`` is
        the brake pedal (0 to 1), which the shift schedule reads.

        ``torque_scale`` (0 to 1) is traction control's cut of engine torque; the pedal still
        sets the converter's stall speed and the shift schedule.
        """
        e, gb = self.engine, self.gearbox
        wheel_radps = np.maximum(rear_omega_radps.mean(axis=-1), 0.0)
        state = self._shift(state, wheel_radps * RPM_PER_RADPS, throttle, brake, dt_s)
        ratio = self.ratios[state.gear] * gb.final_drive
        pedal = np.clip(throttle, 0.0, 1.0)
        locked_rpm = wheel_radps * ratio * RPM_PER_RADPS
        stall_rpm = e.idle_rpm + (gb.converter_stall_rpm - e.idle_rpm) * pedal
        coupled = (locked_rpm >= stall_rpm).astype(float)
        rpm = np.maximum(locked_rpm, stall_rpm)
        converter = 1.0 + (gb.converter_torque_ratio - 1.0) * np.clip(1.0 - locked_rpm / stall_rpm, 0.0, 1.0)
        limiter = np.clip((e.rev_limit_rpm - rpm) / REV_LIMIT_BAND_RPM, 0.0, 1.0)
        limiter = limiter * np.clip((self.top_speed_mps - speed_mps) / SPEED_LIMIT_BAND_MPS, 0.0, 1.0)
        full = np.interp(rpm, self.curve_rpm, self.curve_nm)
        drive = full * pedal * limiter * torque_scale
        # closed throttle with the converter coupled: the engine drags the wheels
        drag = e.drag_torque_nm * (1.0 - pedal) * coupled * (rpm > e.idle_rpm)
        engine_torque = np.where(state.shift_timer_s > 0.0, 0.0, drive - drag)
        total = engine_torque * converter * ratio * np.where(engine_torque > 0, gb.efficiency, 1.0)
        # rolling backwards in a forward gear the converter's turbine turns backwards, the wheel
        # side held at zero: the converter at stall drives forward, as an automatic in D stops a
        # car rolling back and pulls it forward (cutting the drive there left a car that had
        # spun rolling backwards across the grass whatever its throttle)
        lock = np.clip(LSD_GAIN_NMSPRAD * 0.5 * (rear_omega_radps[..., 0] - rear_omega_radps[..., 1]),
                       -(gb.lsd_locking * 0.5 * np.abs(total) + gb.lsd_preload_nm),
                       gb.lsd_locking * 0.5 * np.abs(total) + gb.lsd_preload_nm)
        torque = np.stack([0.5 * total - lock, 0.5 * total + lock], axis=-1)
        return state, PowertrainOutput(wheel_torque_nm=torque, engine_rpm=rpm,
                                       engine_torque_nm=engine_torque, coupled=coupled,
                                       overall_ratio=ratio)
