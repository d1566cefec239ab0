"""The command line: help, track list/show/build, and one-line errors with a non-zero exit."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from study.cli import main


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "study.cli", *args], capture_output=True,
                          text=True, timeout=300)


def test_help_lists_subcommands() -> None:
    out = run("--help")
    assert out.returncode == 0
    assert "track" in out.stdout
    for sub in (["track", "--help"], ["track", "show", "--help"], ["track", "build", "--help"]):
        assert run(*sub).returncode == 0


def test_track_list(capsys) -> None:
    assert main(["track", "list"]) == 0
    out = capsys.readouterr().out
    assert "thunderhill_west" in out and "(default)" in out


def test_track_show_writes_plan_view(tmp_path: Path, capsys) -> None:
    png = tmp_path / "th.png"
    assert main(["track", "show", "thunderhill_west", "--png", str(png)]) == 0
    out = capsys.readouterr().out
    assert "length     2667" in out and "corners" in out and "elevation" in out
    assert "terrain    MuJoCo height field" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 20_000


def test_build_writes_a_loadable_track(tmp_path: Path, survey_dir: Path, capsys) -> None:
    assert main(["track", "build", "thunderhill_west", "--from", str(survey_dir), "--out",
                 str(tmp_path)]) == 0
    assert (tmp_path / "thunderhill_west.csv").exists()
    assert main(["track", "show", str(tmp_path / "thunderhill_west.toml"), "--png",
                 str(tmp_path / "p.png")]) == 0


@pytest.mark.parametrize("content, field", [
    ("# x_m,y_m,w_tr_right_m\n1,2,3\n", "w_tr_left_m"),
    ("# x_m,y_m,w_tr_right_m,w_tr_left_m\n" + "1,2,3,nan\n" * 10, "row 2"),
])
def test_bad_track_file_gives_one_line_and_exit_2(tmp_path: Path, content: str, field: str) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text(content)
    out = run("track", "show", str(bad), "--png", str(tmp_path / "x.png"))
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1
    assert str(bad) in lines[0] and field in lines[0]
    assert not (tmp_path / "x.png").exists()


def test_unknown_track_and_bad_toml(tmp_path: Path) -> None:
    out = run("track", "show", "no_such_track")
    assert out.returncode == 2 and "unknown track" in out.stderr
    toml = tmp_path / "t.toml"
    toml.write_text('name = "t"\nsource = "x"\ncsv = "t.csv"\nmu_track = 7\n')
    out = run("track", "show", str(toml))
    assert out.returncode == 2 and "mu_track" in out.stderr and len(out.stderr.splitlines()) == 1


@pytest.mark.slow
def test_drive_writes_a_log_and_validate_rechecks_it(tmp_path: Path) -> None:
    log = tmp_path / "rest.mcap"
    out = run("drive", "--driver", "rest", "--duration", "3", "--out", str(log))
    assert out.returncode == 0, out.stderr
    assert log.exists() and not Path(str(log) + ".partial").exists()
    # re-measuring the rest figures from the file alone (10 s window shorter than this run: the
    # figure still reads, from the whole 3 s)
    again = run("validate", "vehicle", "--from", str(tmp_path), "--only", "rest")
    assert "movement over 10 s at rest" in again.stdout, again.stderr
    for sub in (["drive", "--help"], ["validate", "vehicle", "--help"], ["bench", "sim", "--help"]):
        assert run(*sub).returncode == 0


@pytest.mark.parametrize("edit, key", [
    (lambda t: t.replace('mass_kg = { value = 2030.0, status = "estimated", note = "published kerb '
                         'mass 1,935 to 1,970 kg; 1,955 kg plus a 75 kg driver" }\n', ""),
     "chassis.mass_kg: missing key"),
    (lambda t: t.replace("[aero]\n", "[aero]\nspoiler_m = { value = 1.0, status = \"estimated\" }\n"),
     "aero.spoiler_m: unknown key"),
    (lambda t: t.replace("wheelbase_m = { value = 2.870", "wheelbase_m = { value = 9.870"),
     "chassis.wheelbase_m"),
    (lambda t: t.replace("yaw_inertia_kgm2 = { value = 4000.0", "yaw_inertia_kgm2 = { value = 9000.0"),
     "chassis.yaw_inertia_kgm2: principal inertias"),
])
def test_bad_parameter_file_gives_one_line(tmp_path: Path, edit, key: str) -> None:
    from vehicles.params import bundled_vehicles_dir

    text = (bundled_vehicles_dir() / "lc500.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(edit(text))
    assert bad.read_text() != text
    out = run("drive", "--vehicle", str(bad), "--duration", "1", "--out", str(tmp_path / "x.mcap"))
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and key in lines[0]
    assert not (tmp_path / "x.mcap").exists()


@pytest.mark.parametrize("content", [b"", b"# x_m,y_m\n1,2\n", b"\x89MCAX0\r\n" + b"0" * 100])
def test_a_log_that_is_not_mcap_gives_one_line(tmp_path: Path, content: bytes) -> None:
    (tmp_path / "rest.mcap").write_bytes(content)
    out = run("validate", "vehicle", "--from", str(tmp_path), "--only", "rest")
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "rest.mcap" in lines[0]


def test_missing_log_gives_one_line(tmp_path: Path) -> None:
    out = run("validate", "vehicle", "--from", str(tmp_path), "--only", "accel")
    assert out.returncode == 2 and "accel.mcap" in out.stderr


@pytest.mark.slow
def test_truncated_or_foreign_logs_are_refused_in_one_line(tmp_path: Path) -> None:
    src = tmp_path / "src"
    out = run("drive", "--scenario", "rest", "--out", str(src / "rest.mcap"))
    assert out.returncode == 0, out.stderr
    assert "movement over 10 s at rest" in out.stdout
    data = (src / "rest.mcap").read_bytes()
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "rest.mcap").write_bytes(data[: len(data) // 2])
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "accel.mcap").write_bytes(data)  # a rest log where an accel log should be
    for folder, name, reason in ((cut, "rest", "truncated"), (foreign, "accel", "driver")):
        res = run("validate", "vehicle", "--from", str(folder), "--only", name)
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 2 and len(lines) == 1, res.stderr
        assert f"{name}.mcap" in lines[0] and reason in lines[0]


def test_paths_that_are_folders_are_refused(tmp_path: Path) -> None:
    res = run("drive", "--vehicle", str(tmp_path), "--duration", "1", "--out",
              str(tmp_path / "x.mcap"))
    assert res.returncode == 2 and str(tmp_path) in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    res = run("drive", "--driver", "rest", "--duration", "1", "--out", str(tmp_path))
    assert res.returncode == 2 and "folder" in res.stderr
    assert not Path(str(tmp_path) + ".partial").exists()
