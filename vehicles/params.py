"""Vehicle parameters: frozen dataclasses loaded from a TOML file, every value marked published or estimated.

A parameter file has one table per subsystem; each key holds ``{ value = ..., status = "published"
| "estimated", note = "..." }``, so the file itself says which figures came from the maker or a road
test and which are engineering estimates. Loading checks for missing and unknown keys and for
values outside each field's physical range, and names the file and key of the first problem.
A new vehicle is a new parameter file: no code changes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from vehicles import DEFAULT_VEHICLE

STATUSES = ("published", "estimated")


class ParameterError(ValueError):
    """A vehicle parameter file that cannot be used; ``str()`` is ``file: key: reason``."""

    def __init__(self, path: str | Path, key: str | None, reason: str) -> None:
        self.path, self.key, self.reason = Path(path), key, reason
        super().__init__(": ".join(p for p in (str(self.path), key, reason) if p))


def _param(lo: float, hi: float, *, length: tuple[int, int] | None = None):
    """A parameter field with its admissible range (and, for lists, admissible length)."""
    return field(metadata={"range": (lo, hi), "length": length})


@dataclass(frozen=True)
class Chassis:
    """Mass properties and dimensions.

    Attributes:
      mass_kg: kerb mass plus driver.
      front_weight_fraction: share of the static weight on the front axle.
      wheelbase_m: front to rear axle.
      track_front_m: front track width.
      track_rear_m: rear track width.
      cg_height_m: centre-of-gravity height above the ground.
      yaw_inertia_kgm2: moment of inertia about the vertical axis.
      roll_inertia_kgm2: moment of inertia about the longitudinal axis.
      pitch_inertia_kgm2: moment of inertia about the lateral axis.
      length_m: overall length.
      width_m: overall width (without mirrors).
      height_m: overall height.
    """

    mass_kg: float = _param(500.0, 5000.0)
    front_weight_fraction: float = _param(0.3, 0.7)
    wheelbase_m: float = _param(1.5, 4.0)
    track_front_m: float = _param(1.0, 2.2)
    track_rear_m: float = _param(1.0, 2.2)
    cg_height_m: float = _param(0.2, 1.2)
    yaw_inertia_kgm2: float = _param(300.0, 15000.0)
    roll_inertia_kgm2: float = _param(100.0, 5000.0)
    pitch_inertia_kgm2: float = _param(300.0, 15000.0)
    length_m: float = _param(2.5, 6.5)
    width_m: float = _param(1.4, 2.6)
    height_m: float = _param(0.9, 2.2)


@dataclass(frozen=True)
class Suspension:
    """Per-corner suspension (front and rear).

    Attributes:
      spring_front_npm: wheel-rate spring stiffness, front corner.
      spring_rear_npm: wheel-rate spring stiffness, rear corner.
      damper_front_nspm: wheel-rate damping, front corner.
      damper_rear_nspm: wheel-rate damping, rear corner.
      antiroll_front_nmprad: front anti-roll bar stiffness (roll moment per roll angle).
      antiroll_rear_nmprad: rear anti-roll bar stiffness.
      travel_m: wheel travel each way from static ride height before the bump stop.
      bump_stop_npm: bump-stop stiffness beyond the travel.
      unsprung_mass_front_kg: wheel, tyre, brake and upright of one front corner.
      unsprung_mass_rear_kg: the same for one rear corner.
    """

    spring_front_npm: float = _param(5e3, 3e5)
    spring_rear_npm: float = _param(5e3, 3e5)
    damper_front_nspm: float = _param(5e2, 5e4)
    damper_rear_nspm: float = _param(5e2, 5e4)
    antiroll_front_nmprad: float = _param(0.0, 3e5)
    antiroll_rear_nmprad: float = _param(0.0, 3e5)
    travel_m: float = _param(0.02, 0.3)
    bump_stop_npm: float = _param(1e4, 5e6)
    unsprung_mass_front_kg: float = _param(5.0, 150.0)
    unsprung_mass_rear_kg: float = _param(5.0, 150.0)


@dataclass(frozen=True)
class Tyres:
    """Tyre sizes and Magic Formula coefficients (pure slip; combined slip by weighting).

    Attributes:
      radius_front_m: unloaded rolling radius, front.
      radius_rear_m: unloaded rolling radius, rear.
      width_front_m: section width, front.
      width_rear_m: section width, rear.
      wheel_inertia_kgm2: spin inertia of one wheel and tyre.
      vertical_stiffness_npm: tyre radial stiffness.
      nominal_load_n: reference load of the load-sensitivity law.
      mu_x: peak longitudinal friction coefficient at the nominal load on the reference surface.
      mu_y: peak lateral friction coefficient at the nominal load on the reference surface.
      load_sensitivity: fractional loss of peak friction per unit of load above nominal.
      bx: Magic Formula stiffness factor, longitudinal.
      cx: Magic Formula shape factor, longitudinal.
      ex: Magic Formula curvature factor, longitudinal.
      by: Magic Formula stiffness factor, lateral.
      cy: Magic Formula shape factor, lateral.
      ey: Magic Formula curvature factor, lateral.
      relaxation_length_m: lateral and longitudinal relaxation length (low-speed treatment).
      rolling_resistance: rolling-resistance coefficient.
    """

    radius_front_m: float = _param(0.2, 0.5)
    radius_rear_m: float = _param(0.2, 0.5)
    width_front_m: float = _param(0.1, 0.4)
    width_rear_m: float = _param(0.1, 0.4)
    wheel_inertia_kgm2: float = _param(0.3, 5.0)
    vertical_stiffness_npm: float = _param(5e4, 1e6)
    nominal_load_n: float = _param(1e3, 1e4)
    mu_x: float = _param(0.5, 2.0)
    mu_y: float = _param(0.5, 2.0)
    load_sensitivity: float = _param(0.0, 0.5)
    bx: float = _param(2.0, 30.0)
    cx: float = _param(1.0, 2.0)
    ex: float = _param(-3.0, 1.0)
    by: float = _param(2.0, 30.0)
    cy: float = _param(1.0, 2.0)
    ey: float = _param(-3.0, 1.0)
    relaxation_length_m: float = _param(0.05, 2.0)
    rolling_resistance: float = _param(0.0, 0.05)


@dataclass(frozen=True)
class Engine:
    """Engine: full-load torque curve and limits.

    Attributes:
      torque_curve_rpm: engine speeds of the full-load curve, increasing.
      torque_curve_nm: full-load torque at those speeds.
      idle_rpm: idle speed.
      rev_limit_rpm: fuel cut-off speed.
      peak_power_kw: rated power (checked against the curve).
      peak_power_rpm: speed of rated power.
      peak_torque_nm: rated torque (checked against the curve).
      peak_torque_rpm: speed of rated torque.
      inertia_kgm2: rotating inertia of the engine.
      drag_torque_nm: engine braking at closed throttle.
    """

    torque_curve_rpm: tuple[float, ...] = _param(0.0, 20000.0, length=(3, 64))
    torque_curve_nm: tuple[float, ...] = _param(0.0, 3000.0, length=(3, 64))
    idle_rpm: float = _param(300.0, 2000.0)
    rev_limit_rpm: float = _param(3000.0, 20000.0)
    peak_power_kw: float = _param(20.0, 1500.0)
    peak_power_rpm: float = _param(1000.0, 20000.0)
    peak_torque_nm: float = _param(50.0, 3000.0)
    peak_torque_rpm: float = _param(500.0, 20000.0)
    inertia_kgm2: float = _param(0.05, 2.0)
    drag_torque_nm: float = _param(0.0, 300.0)


@dataclass(frozen=True)
class Gearbox:
    """Automatic gearbox, final drive and differential.

    Attributes:
      ratios: gear ratios, first gear first.
      final_drive: final-drive ratio.
      shift_time_s: time without drive torque during a shift.
      upshift_rpm: engine speed of an upshift at full throttle.
      downshift_rpm: engine speed below which the box shifts down.
      efficiency: driveline efficiency.
      lsd_locking: limited-slip differential locking coefficient (0 open, 1 locked).
      lsd_preload_nm: locking torque of the differential with no drive torque.
      converter_stall_rpm: torque-converter stall speed at full throttle.
      converter_torque_ratio: torque multiplication of the converter at stall.
      top_speed_limit_kph: electronic speed limit.
    """

    ratios: tuple[float, ...] = _param(0.3, 8.0, length=(1, 12))
    final_drive: float = _param(1.5, 6.0)
    shift_time_s: float = _param(0.02, 1.0)
    upshift_rpm: float = _param(2000.0, 20000.0)
    downshift_rpm: float = _param(800.0, 15000.0)
    efficiency: float = _param(0.7, 1.0)
    lsd_locking: float = _param(0.0, 1.0)
    lsd_preload_nm: float = _param(0.0, 500.0)
    converter_stall_rpm: float = _param(800.0, 6000.0)
    converter_torque_ratio: float = _param(1.0, 3.0)
    top_speed_limit_kph: float = _param(100.0, 500.0)


@dataclass(frozen=True)
class Brakes:
    """Brakes.

    Attributes:
      max_torque_nm: total brake torque at full pedal, all four wheels.
      front_bias: share of brake torque on the front axle.
      abs_slip: longitudinal slip ratio the anti-lock system holds the wheel at.
    """

    max_torque_nm: float = _param(1000.0, 30000.0)
    front_bias: float = _param(0.4, 0.85)
    abs_slip: float = _param(0.03, 0.3)


@dataclass(frozen=True)
class Aero:
    """Aerodynamics.

    Attributes:
      drag_coefficient: Cd.
      frontal_area_m2: A.
      lift_coefficient: Cl (positive lifts the car).
      front_lift_fraction: share of the lift on the front axle.
      air_density_kgpm3: air density.
    """

    drag_coefficient: float = _param(0.15, 1.5)
    frontal_area_m2: float = _param(1.0, 5.0)
    lift_coefficient: float = _param(-3.0, 1.0)
    front_lift_fraction: float = _param(0.0, 1.0)
    air_density_kgpm3: float = _param(0.9, 1.4)


@dataclass(frozen=True)
class Steering:
    """Steering.

    Attributes:
      max_angle_rad: largest mean road-wheel angle.
      rate_limit_radps: largest rate of change of the road-wheel angle.
      ackermann: fraction of full Ackermann geometry (0 parallel, 1 full).
    """

    max_angle_rad: float = _param(0.2, 1.0)
    rate_limit_radps: float = _param(0.1, 5.0)
    ackermann: float = _param(0.0, 1.2)


@dataclass(frozen=True)
class VehicleParams:
    """A vehicle's parameters, one dataclass per subsystem.

    Attributes:
      name: short identifier, e.g. ``lc500``.
      description: what the vehicle is.
      chassis: mass properties and dimensions.
      suspension: springs, dampers, anti-roll bars, travel.
      tyres: sizes and Magic Formula coefficients.
      engine: torque curve and limits.
      gearbox: gears, final drive, differential, speed limit.
      brakes: brake torque, bias, anti-lock slip.
      aero: drag and lift.
      steering: steering limits and geometry.
      status: ``section.key`` -> ``published`` or ``estimated``.
      digest: SHA-256 of the parameter file's bytes (cache key for derived results).
    """

    name: str
    description: str
    chassis: Chassis
    suspension: Suspension
    tyres: Tyres
    engine: Engine
    gearbox: Gearbox
    brakes: Brakes
    aero: Aero
    steering: Steering
    status: dict[str, str] = field(compare=False, repr=False)
    digest: str = field(compare=False, repr=False)


SECTIONS: dict[str, type] = {
    "chassis": Chassis, "suspension": Suspension, "tyres": Tyres, "engine": Engine,
    "gearbox": Gearbox, "brakes": Brakes, "aero": Aero, "steering": Steering,
}


def _value(path: Path, key: str, spec: dataclasses.Field, entry: Any) -> Any:
    if not isinstance(entry, dict) or "value" not in entry or "status" not in entry:
        raise ParameterError(path, key, "needs { value = ..., status = \"published\" | "
                             "\"estimated\" }")
    extra = set(entry) - {"value", "status", "note"}
    if extra:
        raise ParameterError(path, key, f"unknown field {sorted(extra)[0]!r}")
    if entry["status"] not in STATUSES:
        raise ParameterError(path, key, f"status must be one of {', '.join(STATUSES)}, got "
                             f"{entry['status']!r}")
    lo, hi = spec.metadata["range"]
    length = spec.metadata["length"]
    raw = entry["value"]
    items = raw if length is not None else [raw]
    if length is not None and (not isinstance(raw, list) or not length[0] <= len(raw) <= length[1]):
        raise ParameterError(path, key, f"must be a list of {length[0]} to {length[1]} numbers")
    for v in items:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ParameterError(path, key, f"not a number: {v!r}")
        if not lo <= v <= hi:
            raise ParameterError(path, key, f"{v:g} is outside [{lo:g}, {hi:g}]")
    return tuple(float(v) for v in raw) if length is not None else float(raw)


def _consistency(path: Path, p: VehicleParams) -> None:
    c = p.chassis
    i_roll, i_pitch, i_yaw = c.roll_inertia_kgm2, c.pitch_inertia_kgm2, c.yaw_inertia_kgm2
    if i_roll + i_pitch < i_yaw or i_roll + i_yaw < i_pitch or i_pitch + i_yaw < i_roll:
        raise ParameterError(path, "chassis.yaw_inertia_kgm2", "principal inertias must satisfy "
                             "the triangle inequality (each at most the sum of the other two)")
    e, g = p.engine, p.gearbox
    rpm, nm = e.torque_curve_rpm, e.torque_curve_nm
    if len(rpm) != len(nm):
        raise ParameterError(path, "engine.torque_curve_nm", "needs one torque per curve speed")
    if any(b <= a for a, b in zip(rpm, rpm[1:])):
        raise ParameterError(path, "engine.torque_curve_rpm", "speeds must increase")
    if not rpm[0] <= e.idle_rpm < e.rev_limit_rpm <= rpm[-1]:
        raise ParameterError(path, "engine.rev_limit_rpm", "idle and rev limit must lie on the "
                             "torque curve, idle below the limit")
    dense = np.linspace(rpm[0], e.rev_limit_rpm, 2000)
    torque = np.interp(dense, rpm, nm)
    power_kw = torque * dense * np.pi / 30.0 / 1000.0
    if abs(power_kw.max() / e.peak_power_kw - 1.0) > 0.02:
        raise ParameterError(path, "engine.torque_curve_nm", f"curve peaks at {power_kw.max():.0f} "
                             f"kW, rated power is {e.peak_power_kw:g} kW")
    if abs(torque.max() / e.peak_torque_nm - 1.0) > 0.02:
        raise ParameterError(path, "engine.torque_curve_nm", f"curve peaks at {torque.max():.0f} "
                             f"N m, rated torque is {e.peak_torque_nm:g} N m")
    if any(b >= a for a, b in zip(g.ratios, g.ratios[1:])):
        raise ParameterError(path, "gearbox.ratios", "ratios must decrease from first gear")
    if not g.downshift_rpm < g.upshift_rpm <= e.rev_limit_rpm:
        raise ParameterError(path, "gearbox.upshift_rpm", "needs downshift < upshift <= rev limit")


def load_vehicle_file(path: str | Path) -> VehicleParams:
    """Load and check a vehicle parameter file."""
    path = Path(path)
    try:
        blob = path.read_bytes()
        doc = tomllib.loads(blob.decode("utf-8"))
    except FileNotFoundError:
        raise ParameterError(path, None, "file not found") from None
    except OSError as exc:  # a folder, no permission
        raise ParameterError(path, None, f"cannot read: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ParameterError(path, None, f"not valid TOML: {exc}") from None
    for key in ("name", "description"):
        if not isinstance(doc.get(key), str):
            raise ParameterError(path, key, "missing or not a string")
    unknown = set(doc) - {"name", "description"} - set(SECTIONS)
    if unknown:
        raise ParameterError(path, sorted(unknown)[0], "unknown key")
    built: dict[str, Any] = {}
    status: dict[str, str] = {}
    for section, cls in SECTIONS.items():
        table = doc.get(section)
        if not isinstance(table, dict):
            raise ParameterError(path, section, "missing table")
        specs = {f.name: f for f in dataclasses.fields(cls)}
        unknown_keys = sorted(set(table) - set(specs))
        if unknown_keys:
            raise ParameterError(path, f"{section}.{unknown_keys[0]}", "unknown key")
        values = {}
        for key, spec in specs.items():
            full = f"{section}.{key}"
            if key not in table:
                raise ParameterError(path, full, "missing key")
            values[key] = _value(path, full, spec, table[key])
            status[full] = table[key]["status"]
        built[section] = cls(**values)
    params = VehicleParams(name=doc["name"], description=doc["description"], status=status,
                           digest=hashlib.sha256(blob).hexdigest(), **built)
    _consistency(path, params)
    return params


def bundled_vehicles_dir() -> Path:
    return Path(str(resources.files("assets"))) / "vehicles"


def list_vehicles() -> list[str]:
    return sorted(p.stem for p in bundled_vehicles_dir().glob("*.toml"))


def load_vehicle(name_or_path: str | Path = DEFAULT_VEHICLE) -> VehicleParams:
    """A bundled vehicle by name (``lc500``) or a parameter file by path."""
    text = str(name_or_path)
    if text in list_vehicles():
        return load_vehicle_file(bundled_vehicles_dir() / f"{text}.toml")
    return load_vehicle_file(Path(text))
