"""Vehicle parameter files: the LC500 against its published figures, and bad files refused."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from vehicles.params import ParameterError, bundled_vehicles_dir, list_vehicles, load_vehicle

LC500 = bundled_vehicles_dir() / "lc500.toml"


def test_lc500_published_figures() -> None:
    p = load_vehicle("lc500")
    assert "lc500" in list_vehicles()
    # figures from ../shared/reference/lc500.md
    assert p.chassis.wheelbase_m == pytest.approx(2.870)
    assert p.chassis.front_weight_fraction == pytest.approx(0.52)
    assert (p.chassis.length_m, p.chassis.width_m, p.chassis.height_m) == pytest.approx(
        (4.760, 1.920, 1.345))
    assert 1935.0 <= p.chassis.mass_kg - 75.0 <= 1970.0  # kerb mass plus a driver
    assert p.tyres.width_front_m == pytest.approx(0.245)
    assert p.tyres.width_rear_m == pytest.approx(0.275)
    # 245/40 R21 and 275/35 R21
    assert p.tyres.radius_front_m == pytest.approx((21 * 25.4 + 2 * 245 * 0.40) / 2000, abs=1e-3)
    assert p.tyres.radius_rear_m == pytest.approx((21 * 25.4 + 2 * 275 * 0.35) / 2000, abs=1e-3)
    assert len(p.gearbox.ratios) == 10
    assert p.gearbox.top_speed_limit_kph == pytest.approx(270.0)
    assert p.aero.drag_coefficient == pytest.approx(0.33)
    assert p.engine.rev_limit_rpm == pytest.approx(7300.0)


def test_lc500_torque_curve_meets_rated_power_and_torque() -> None:
    e = load_vehicle("lc500").engine
    rpm = np.linspace(e.torque_curve_rpm[0], e.rev_limit_rpm, 5000)
    torque = np.interp(rpm, e.torque_curve_rpm, e.torque_curve_nm)
    power_kw = torque * rpm * np.pi / 30000.0
    assert power_kw.max() == pytest.approx(351.0, rel=0.01)
    assert rpm[np.argmax(power_kw)] == pytest.approx(7100.0, abs=100.0)
    assert torque.max() == pytest.approx(540.0, rel=0.01)
    assert rpm[np.argmax(torque)] == pytest.approx(4800.0, abs=100.0)


def test_every_value_is_marked_published_or_estimated() -> None:
    p = load_vehicle("lc500")
    assert set(p.status.values()) <= {"published", "estimated"}
    assert {"published", "estimated"} <= set(p.status.values())
    assert p.status["chassis.wheelbase_m"] == "published"
    assert p.status["chassis.cg_height_m"] == "estimated"
    assert len(p.digest) == 64


def test_second_vehicle_is_just_a_file(tmp_path: Path) -> None:
    text = LC500.read_text().replace('name = "lc500"', 'name = "lc500_heavy"')
    text = re.sub(r"mass_kg = \{ value = [0-9.]+", "mass_kg = { value = 2300.0", text)
    path = tmp_path / "heavy.toml"
    path.write_text(text)
    p = load_vehicle(path)
    assert p.name == "lc500_heavy" and p.chassis.mass_kg == 2300.0
    assert p.digest != load_vehicle("lc500").digest


def _edit(tmp_path: Path, old: str, new: str) -> Path:
    text = LC500.read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize("old, new, key, reason", [
    ("wheelbase_m = { value = 2.870, status = \"published\" }\n", "", "chassis.wheelbase_m",
     "missing key"),
    ("[brakes]\n", "[brakes]\nfade_factor = { value = 1.0, status = \"estimated\" }\n",
     "brakes.fade_factor", "unknown key"),
    ("mass_kg = { value = 2030.0", "mass_kg = { value = -5.0", "chassis.mass_kg", "outside"),
    ("front_bias = { value = 0.62", "front_bias = { value = 1.5", "brakes.front_bias", "outside"),
    ("abs_slip = { value = 0.12, status = \"estimated\" }", "abs_slip = { value = 0.12, status = "
     "\"guessed\" }", "brakes.abs_slip", "status must be"),
    ("ackermann = { value = 0.5", "ackermann = { value = \"half\"", "steering.ackermann",
     "not a number"),
    ("[aero]\n", "[aero]\n[wings]\n", "wings", "unknown key"),
    ("peak_power_kw = { value = 351.0", "peak_power_kw = { value = 400.0",
     "engine.torque_curve_nm", "rated power"),
])
def test_bad_parameter_file_names_file_and_key(tmp_path: Path, old, new, key, reason) -> None:
    path = _edit(tmp_path, old, new)
    with pytest.raises(ParameterError) as info:
        load_vehicle(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(str(path)) and key in message and reason in message


def test_not_toml_and_missing(tmp_path: Path) -> None:
    bad = tmp_path / "x.toml"
    bad.write_text("this is = = not toml")
    with pytest.raises(ParameterError, match="not valid TOML"):
        load_vehicle(bad)
    with pytest.raises(ParameterError, match="file not found"):
        load_vehicle(tmp_path / "none.toml")
