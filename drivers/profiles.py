"""Driver profiles: what each human-proxy student is like (its limits, habits, hearing and learning), read from assets/drivers/profiles.toml, and the population sampled between the novice and the intermediate.

A profile's values and the reasoning behind each live in the profiles file, as the vehicle's do;
a user's own profile is a TOML file naming a bundled base and the fields it changes. Anything
unknown, missing or out of range is a ``ProfileError`` naming the file and field.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np


class ProfileError(ValueError):
    """A driver profile that is unknown or out of range; ``str()`` names the profile and field."""


_RANGES: dict[str, tuple[float, float]] = {
    "reaction_s": (0.05, 0.6),
    "steer_noise_rad": (0.0, 0.05),
    "pedal_noise": (0.0, 0.3),
    "noise_tau_s": (0.05, 3.0),
    "steer_lag_s": (0.02, 0.5),
    "pedal_lag_s": (0.02, 0.8),
    "grip_fraction": (0.5, 1.05),
    "grip_ceiling": (0.5, 1.05),
    "brake_decel_mps2": (2.0, 11.0),
    "brake_point_sd_m": (0.0, 40.0),
    "turn_in_sd_m": (0.0, 20.0),
    "line_bias_sd_m": (0.0, 3.0),
    "track_use": (0.3, 1.0),
    "slow_in": (0.0, 1.0),
    "learning_rate": (0.0, 1.0),
    "compliance": (0.0, 1.0),
    "instruction_latency_s": (0.1, 3.0),
    "instruction_gain": (0.0, 3.0),
    "retention": (0.0, 1.0),
    "throttle_late_sd_m": (0.0, 40.0),
}


@dataclass(frozen=True)
class DriverProfile:
    """One student's driving, hearing and learning.

    Attributes:
      name: the profile's name (a named profile's, or a sampled student's).
      reaction_s: delay between the car's motion and the student's response to it.
      steer_noise_rad: standard deviation of the motor noise on the road-wheel angle.
      pedal_noise: standard deviation of the motor noise on each pedal (0 to 1 pedal units).
      noise_tau_s: correlation time of the motor noise.
      steer_lag_s: time constant of the student's steering (smoothness).
      pedal_lag_s: time constant of its pedal work.
      grip_fraction: share of the racing line's cornering grip (lateral acceleration) it dares to
        use at first.
      grip_ceiling: the share it thinks it may reach: its first uncertainty about its grip share
        is the gap to it (plus ``UNSURE_GRIP``).
      brake_decel_mps2: the deceleration it dares to brake with.
      brake_point_sd_m: spread of its braking point per corner (a novice's early: always
        early, by this spread).
      turn_in_sd_m: spread of its turn-in per corner (always early, by this spread).
      line_bias_sd_m: spread of its lateral bias from the racing line per corner (positive: left).
      slow_in: how much of its slowing for a corner it does before turning in (1: all of it, the
        apex speed from turn-in on; 0: the line's trail braking).
      track_use: share of the racing line's offset from the centre line that its own line takes
        (below 1: it keeps away from the edges).
      learning_rate: the share of its uncertainty about a corner that a clean pass takes away
        (familiarity: how fast it grows sure, and so how fast its trials narrow).
      compliance: probability that it acts on an instruction it hears, and its first trust in
        the coach.
      instruction_latency_s: time from hearing an instruction to acting on it.
      instruction_gain: how far an instruction moves the dimension it names, in units of its
        uncertainty about it, at full trust.
      retention: share of an instruction's change it keeps for good (the rest fades lap by
        lap).
      throttle_late_sd_m: spread of how long past the apex it waits before it accelerates (a
        novice's late throttle: always late, by its own spread per corner).
    """

    name: str = "custom"
    reaction_s: float = 0.25
    steer_noise_rad: float = 0.004
    pedal_noise: float = 0.04
    noise_tau_s: float = 0.5
    steer_lag_s: float = 0.12
    pedal_lag_s: float = 0.15
    grip_fraction: float = 0.85
    grip_ceiling: float = 0.95
    brake_decel_mps2: float = 7.0
    brake_point_sd_m: float = 8.0
    turn_in_sd_m: float = 4.0
    line_bias_sd_m: float = 0.8
    track_use: float = 0.85
    slow_in: float = 0.6
    learning_rate: float = 0.15
    compliance: float = 0.8
    instruction_latency_s: float = 0.6
    instruction_gain: float = 1.0
    retention: float = 0.7
    throttle_late_sd_m: float = 8.0

    def validate(self) -> DriverProfile:
        """The profile itself; a value out of range is a ``ProfileError`` naming it."""
        for name, (lo, hi) in _RANGES.items():
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and lo <= value <= hi):
                raise ProfileError(f"profile {self.name!r}: {name} = {value!r} is outside "
                                   f"[{lo:g}, {hi:g}]")
        if self.grip_ceiling < self.grip_fraction:
            raise ProfileError(f"profile {self.name!r}: grip_ceiling {self.grip_ceiling:g} is "
                               f"below grip_fraction {self.grip_fraction:g}")
        return self


PROFILES_FILE = Path(str(resources.files("assets"))) / "drivers" / "profiles.toml"
_POPULATION_KEYS = ("field_skill_sd", "field_skill_low", "field_skill_high")


def _value(path: Path, key: str, entry) -> float:
    value = entry.get("value") if isinstance(entry, dict) else entry
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ProfileError(f"{path}: {key}: not a number")
    return float(value)


def _profile_of(path: Path, where: str, table: dict, base: DriverProfile | None,
                name: str) -> DriverProfile:
    """One profile from a TOML table: its fields (``{ value, note }`` or a bare number), over
    ``base``'s where it names one (every field otherwise)."""
    fields = [f.name for f in dataclasses.fields(DriverProfile) if f.name != "name"]
    for key in table:
        if key not in fields:
            raise ProfileError(f"{path}: {where}{key}: unknown field")
    values = {}
    for key in fields:
        if key in table:
            values[key] = _value(path, where + key, table[key])
            lo, hi = _RANGES[key]
            if not lo <= values[key] <= hi:
                raise ProfileError(f"{path}: {where}{key} = {values[key]:g} is outside "
                                   f"[{lo:g}, {hi:g}]")
        elif base is not None:
            values[key] = getattr(base, key)
        else:
            raise ProfileError(f"{path}: {where}{key}: missing field")
    made = DriverProfile(name=name, **values)
    if made.grip_ceiling < made.grip_fraction:
        raise ProfileError(f"{path}: {where}grip_ceiling {made.grip_ceiling:g} is below "
                           f"grip_fraction {made.grip_fraction:g}")
    return made


def _read_toml(path: Path) -> dict:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ProfileError(f"{path}: file not found") from None
    except OSError as exc:
        raise ProfileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ProfileError(f"{path}: not valid TOML: {exc}") from None


def load_profiles(path: Path = PROFILES_FILE) -> tuple[dict[str, DriverProfile],
                                                        dict[str, float]]:
    """The named profiles (``[profiles.NAME]`` tables, every field given) and the population's
    settings (``[population]``) of a profiles file; anything unknown, missing or out of range
    is a ``ProfileError`` naming the file and field."""
    path = Path(path)
    doc = _read_toml(path)
    for key in doc:
        if key not in ("profiles", "population"):
            raise ProfileError(f"{path}: {key}: unknown table")
    tables = doc.get("profiles")
    if not isinstance(tables, dict) or not tables:
        raise ProfileError(f"{path}: profiles: missing table")
    named = {name: _profile_of(path, f"profiles.{name}.", table, None, name)
             for name, table in tables.items()}
    population = doc.get("population", {})
    for key in population:
        if key not in _POPULATION_KEYS:
            raise ProfileError(f"{path}: population.{key}: unknown field")
    settings = {}
    for key in _POPULATION_KEYS:
        if key not in population:
            raise ProfileError(f"{path}: population.{key}: missing field")
        settings[key] = _value(path, f"population.{key}", population[key])
    if not 0.0 <= settings["field_skill_sd"] <= 1.0:
        raise ProfileError(f"{path}: population.field_skill_sd = "
                           f"{settings['field_skill_sd']:g} is outside [0, 1]")
    if settings["field_skill_low"] >= settings["field_skill_high"]:
        raise ProfileError(f"{path}: population.field_skill_low is not below field_skill_high")
    return named, settings


def load_profile_file(path: Path) -> DriverProfile:
    """One student's profile from a TOML file: ``name``, optionally ``base`` (a bundled
    profile's name, whose fields it keeps where it names none), and its fields."""
    path = Path(path)
    doc = dict(_read_toml(path))
    name = doc.pop("name", path.stem)
    base_name = doc.pop("base", None)
    if not isinstance(name, str):
        raise ProfileError(f"{path}: name: not a string")
    base = None
    if base_name is not None:
        if base_name not in PROFILES:
            raise ProfileError(f"{path}: base: unknown profile {base_name!r}; known: "
                               f"{', '.join(PROFILES)}")
        base = PROFILES[base_name]
    return _profile_of(path, "", doc, base, name)


PROFILES, POPULATION = load_profiles()


def profile(name: str) -> DriverProfile:
    """A named profile, or one read from a ``.toml`` file (``load_profile_file``); an unknown
    name is a ``ProfileError`` listing the known ones."""
    if str(name).endswith(".toml"):
        return load_profile_file(Path(name))
    try:
        return PROFILES[name]
    except KeyError:
        raise ProfileError(f"unknown driver profile {name!r}; known: "
                           f"{', '.join(PROFILES)} (or a .toml profile file)") from None


def sample_population(n: int, seed: int, skill_range: tuple[float, float] = (0.0, 1.0),
                      stratified: bool = False) -> list[DriverProfile]:
    """``n`` students from novice (skill 0) to intermediate (skill 1), the paper's students.

    Each student has a skill; each of its fields is the novice-to-intermediate interpolation at
    that skill moved by its own draw (a spread of the profiles file's ``field_skill_sd`` in skill), so a student is
    better at some things than others. The field's skill stays within ``field_skill_low`` to ``field_skill_high``: a
    student of the population never dares more of the car's grip than a little beyond the
    intermediate (a spread in proportion to the grip share itself put some above the racing
    line's, who then crashed once a lap). ``stratified`` draws one skill in each of ``n`` equal
    slices of the range, lowest first."""
    rng = np.random.default_rng([seed, 7])
    lo, hi = PROFILES["novice"], PROFILES["intermediate"]
    spread = POPULATION["field_skill_sd"]
    skill_range_of_field = (POPULATION["field_skill_low"], POPULATION["field_skill_high"])
    skills = rng.uniform(*skill_range, size=n)
    if stratified:
        # one skill in each of n equal slices of the range, lowest first (a paired study's
        # subjects then span the range however few they are)
        a, b = skill_range
        skills = a + (b - a) * (np.arange(n) + (skills - a) / max(b - a, 1e-12)) / n
    out = []
    for i, skill in enumerate(skills):
        values = {}
        for f in dataclasses.fields(DriverProfile):
            if f.name == "name":
                continue
            a, b = getattr(lo, f.name), getattr(hi, f.name)
            at = float(np.clip(skill + spread * rng.standard_normal(), *skill_range_of_field))
            r_lo, r_hi = _RANGES[f.name]
            values[f.name] = float(np.clip(a + at * (b - a), r_lo, r_hi))
        values["grip_ceiling"] = max(values["grip_ceiling"], values["grip_fraction"])
        out.append(DriverProfile(name=f"student_{seed}_{i:03d}_skill_{skill:.2f}",
                                 **values).validate())
    return out
