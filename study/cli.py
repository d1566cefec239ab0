"""The ``trackcoach`` command line: one subcommand per job, one-line errors, non-zero exit codes."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from typing import TYPE_CHECKING

import numpy as np

# only light modules here: `view` must open a log within its budget, and the track, solver and
# simulation stacks cost seconds to import; each command imports what it uses
from sim.logs.schema import LogFileError
from vehicles.params import ParameterError, load_vehicle

if TYPE_CHECKING:
    from tracks.geometry import Track

DRIVERS = ("path_follower", "accel", "braking", "step_steer", "rest", "expert", "human")

EXIT_BAD_INPUT = 2


class CliError(Exception):
    """A user mistake the command line reports in one line."""


def _summary(track: Track) -> list[str]:
    s = np.arange(0.0, track.length_m, 1.0)
    wl, wr = track.widths(s)
    width = wl + wr
    z = track.elevation(s)
    corners = track.corners()
    return [
        f"track      {track.name}",
        f"source     {track.source}",
        f"length     {track.length_m:.1f} m",
        f"width      {width.min():.1f} to {width.max():.1f} m (mean {width.mean():.1f} m)",
        f"elevation  {z.min():.1f} to {z.max():.1f} m (range {z.max() - z.min():.1f} m)",
        f"corners    {len(corners)}",
        f"friction   track {track.mu_track:g}, off track {track.mu_offtrack:g}",
    ]


def _track_list(args: argparse.Namespace) -> int:
    from tracks.catalog import DEFAULT_TRACK, list_tracks, load_track

    for name in list_tracks():
        track = load_track(name)
        default = "  (default)" if name == DEFAULT_TRACK else ""
        print(f"{name:20s} {track.length_m / 1000:6.3f} km  {track.source}{default}")
    return 0


def _track_show(args: argparse.Namespace) -> int:
    from study.figures import plan_view
    from tracks.catalog import load_track

    import mujoco

    from tracks.heightfield import build_heightfield

    track = load_track(args.name)
    print("\n".join(_summary(track)))
    field = build_heightfield(track)
    spec = mujoco.MjSpec()
    field.add_to_spec(spec)
    spec.compile()
    rows, cols = field.heights_m.shape
    print(f"terrain    MuJoCo height field {cols} x {rows} nodes at {field.cell_m:g} m, "
          f"{field.heights_m.min():.1f} to {field.heights_m.max():.1f} m")
    png = Path(args.png) if args.png else Path(f"{track.name}.png")
    plan_view(track, png)
    print(f"plan view  {png}")
    return 0


def _track_build(args: argparse.Namespace) -> int:
    from tracks.catalog import bundled_dir, write_track
    from tracks.thunderhill import build_thunderhill_west

    builders = {"thunderhill_west": build_thunderhill_west}
    if args.name not in builders:
        raise CliError(f"no survey builder for {args.name!r}; known: {', '.join(builders)}")
    track, report = builders[args.name](args.source)
    out = Path(args.out) if args.out else bundled_dir()
    toml_path = write_track(track, out, altitude_datum_m=round(report.altitude_datum_m, 3))
    print("\n".join(_summary(track)))
    print(f"rigid fit  rotation {report.fit_rotation_deg:.3f} deg, translation "
          f"({report.fit_translation_m[0]:.2f}, {report.fit_translation_m[1]:.2f}) m, "
          f"RMS {report.fit_rms_m:.2f} m over the RTK centre trace")
    print(f"elevation  {report.elevation_points} RTK points, datum {report.altitude_datum_m:.2f} m")
    print(f"written    {toml_path}")
    return 0


def _validate_vehicle(args: argparse.Namespace) -> int:
    from study.validate import SCENARIOS, measure_log, run_scenario, table

    params = load_vehicle(args.vehicle)
    names = args.only or list(SCENARIOS)
    unknown = [n for n in names if n not in SCENARIOS]
    if unknown:
        raise CliError(f"unknown scenario {unknown[0]!r}; known: {', '.join(SCENARIOS)}")
    figures = []
    for name in names:
        if args.source:
            figures += measure_log(name, Path(args.source) / f"{name}.mcap", params)
        else:
            print(f"running {name} ...", file=sys.stderr, flush=True)
            figures += run_scenario(name, params, Path(args.out))
    print(table(figures))
    return 0 if all(f.passed for f in figures) else 1


def _drive(args: argparse.Namespace) -> int:
    from drivers.scripted import BrakeFromSpeed, PathFollower, PedalSchedule, StepSteer
    from sim.run import drive
    from sim.world import build_world
    from tracks.catalog import load_track

    params = load_vehicle(args.vehicle)
    out = Path(args.out)
    if out.is_dir() or not out.parent.is_dir() and out.parent.exists():
        raise CliError(f"{out}: --out must be a file path, not a folder")
    if args.scenario:
        from study.validate import SCENARIOS, measure_log, table

        if args.scenario not in SCENARIOS:
            raise CliError(f"unknown scenario {args.scenario!r}; known: {', '.join(SCENARIOS)}")
        SCENARIOS[args.scenario].run(params, out)
        print(table(measure_log(args.scenario, out, params)))
        print(f"log {out}")
        return 0
    track = load_track(args.track)
    if args.duration <= 0:
        raise CliError(f"--duration must be positive, got {args.duration:g}")
    world = build_world(track, params)
    drivers = {
        "path_follower": lambda: PathFollower(track, speed_mps=args.speed, lateral_g=0.6,
                                              wheelbase_m=params.chassis.wheelbase_m),
        "accel": lambda: PedalSchedule(lambda t: 1.0 + 0.0 * t, name="accel"),
        "braking": lambda: BrakeFromSpeed(entry_mps=args.speed),
        "step_steer": lambda: StepSteer(args.speed, 0.03, 5.0),
        "rest": lambda: PedalSchedule(lambda t: 0.0 * t, lambda t: 0.3 + 0.0 * t, name="rest"),
        "expert": lambda: _expert(track, params),
    }
    metadata = {}
    if args.driver == "human":
        driver, line_csv = _human(track, params, world, args)
        metadata = {"coach": args.coach, "driver_profile": args.profile}
    else:
        driver = drivers[args.driver]()
    attachments = {}
    if args.driver == "expert":
        attachments["raceline.csv"] = ("text/csv", driver.line_csv)
    if args.driver == "human":
        attachments["raceline.csv"] = ("text/csv", line_csv)
    result = drive(world, driver, args.duration, log_paths=[Path(args.out)], laps=args.laps,
                   seed=args.seed, attachments=attachments, metadata=metadata)
    if args.driver == "expert":
        ms = np.array(driver.stats.solve_ms)
        print(f"expert     {ms.size} solves, median {np.median(ms):.1f} ms, 99th percentile "
              f"{np.percentile(ms, 99):.1f} ms, {driver.stats.fallbacks} fallbacks, "
              f"{driver.stats.recoveries} recovery periods")
    for lap in result.laps:
        print(f"lap {lap.lap}: {lap.lap_time:.2f} s, out of bounds {lap.out_of_bounds_fraction:.1%}"
              f"{'' if lap.valid else ' (invalid)'}")
    t_end = float(result.samples["t"][-1, 0])
    print(f"drove {t_end:.1f} s, {'valid' if result.valid[0] else 'DIVERGED'}; log {args.out}")
    return 0 if result.valid[0] else 1


def _raceline(args: argparse.Namespace) -> int:
    from drivers.raceline import (RacelineSettings, cache_key, solve_raceline,
                                  write_raceline_csv)
    from study.figures import raceline_view
    from tracks.catalog import load_track

    track = load_track(args.track)
    params = load_vehicle(args.vehicle)
    if not 0.5 <= args.ds <= 20.0:
        raise CliError(f"--ds must be between 0.5 and 20 m, got {args.ds:g}")
    settings = RacelineSettings(ds_m=args.ds)
    print(f"solving    {track.name}, {params.name}, stations every {args.ds:g} m ...",
          file=sys.stderr, flush=True)
    line, report = solve_raceline(track, params, settings)
    out = Path(args.out) if args.out else Path("out") / f"{track.name}_{params.name}.csv"
    png = Path(args.png) if args.png else out.with_suffix(".png")
    write_raceline_csv(line, out, {"track": track.name, "vehicle": params.name,
                                   "key": cache_key(track, params, settings)})
    raceline_view(track, line, png)
    gap = report.qss_lap_time_s / line.lap_time_s - 1.0
    print(f"lap time   {line.lap_time_s:.2f} s (top speed {line.vx_mps.max() * 3.6:.0f} km/h)")
    print(f"solve      {report.solve_s:.1f} s in {report.iterations} iterations "
          f"({report.status}); model built in {report.build_s:.1f} s; {report.stations} "
          f"stations of {report.ds_m:.2f} m")
    print(f"cross-check quasi-steady-state lap along the line {report.qss_lap_time_s:.2f} s "
          f"({gap:+.1%})")
    print(f"written    {out}, {png}")
    return 0


def _human(track: Track, params, world, args):
    """A human-proxy student of the named profile, taught by the named coach."""
    from coach.checkpoint import CheckpointError
    from drivers.human import HumanDriver, ProfileError, profile
    from study.coaching import CoachedDriver, teacher_for

    try:
        student_profile = profile(args.profile)
    except ProfileError as exc:
        raise CliError(str(exc)) from None
    line, path = _racing_line(track, params)
    try:
        teacher = teacher_for(args.coach, track, line, 1)
    except (ValueError, CheckpointError) as exc:
        raise CliError(str(exc)) from None
    students = HumanDriver(track, line, params, [student_profile], seed=args.seed,
                           control_dt_s=world.config.control_dt_s)
    return CoachedDriver(students, teacher), path.read_bytes()


def _racing_line(track: Track, params):
    """The track's racing line: the shipped one, else a cached or fresh solve; and its file."""
    from drivers.expert import cache_dir
    from drivers.raceline import RacelineSettings, cache_key, cached_raceline
    from tracks.racing_line import read_meta, read_raceline_csv, shipped_path

    shipped = shipped_path(track.name, params.name)
    if shipped.exists() and read_meta(shipped).get("key") == cache_key(track, params,
                                                                       RacelineSettings()):
        return read_raceline_csv(shipped), shipped
    print(f"solving the racing line of {track.name} ...", file=sys.stderr, flush=True)
    line, _, path = cached_raceline(track, params, cache_dir().parent / "racelines")
    return line, path


def _expert(track: Track, params):
    """The expert on the track's racing line."""
    from drivers.expert import ExpertDriver

    line, path = _racing_line(track, params)
    driver = ExpertDriver(track, line, params)
    driver.line_csv = path.read_bytes()
    return driver


def _dataset(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from study.dataset import DatasetConfig, DatasetError, generate

    cfg = DatasetConfig(track=args.track, vehicle=args.vehicle, shards=args.shards,
                        students=args.students, laps=args.laps, seed=args.seed,
                        coach=args.coach, stride_s=args.stride, gamma=args.gamma,
                        expert_laps=args.expert_laps)
    try:
        cfg.validate()
        with tqdm(total=cfg.shards, desc="shards", unit="shard") as bar:
            manifest = generate(cfg, args.out, workers=args.workers,
                                progress=lambda index, entry: bar.update(1),
                                backend="ray" if args.ray else "process")
    except DatasetError as exc:
        raise CliError(str(exc)) from None
    print(f"data set   {args.out}: {manifest['windows']} windows in {len(manifest['shards'])} "
          f"shards ({cfg.coach} coach, seed {cfg.seed})")
    return 0


def _population(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from tracks.racing_line import read_raceline_csv, shipped_path
    from study.instruction_effects import EffectsError
    from study.population import (PopulationConfig, PopulationError, check_folder,
                                  drive_population, reference_lap_s, write_summary)
    from tracks.catalog import load_track

    cfg = PopulationConfig(track=args.track, vehicle=args.vehicle, students=args.students,
                           laps=args.laps, seed=args.seed, coach=args.coach, gamma=args.gamma)
    try:
        cfg.validate()
        if args.expert_log:
            reference_lap_s(args.expert_log, 0.0)  # a bad reference log fails before the drive
        if args.against:
            from dataclasses import asdict

            from study.instruction_effects import check_against
            check_against(asdict(cfg), args.against)
        check_folder(cfg, args.out)
        track, params = load_track(cfg.track), load_vehicle(cfg.vehicle)
        with tqdm(total=cfg.students * cfg.laps, desc="laps", unit="lap") as bar:
            logs = drive_population(cfg, args.out, workers=args.workers, progress=bar.update)
            bar.update(bar.total - bar.n)  # a session's last lap ends the drive, uncounted
        line = read_raceline_csv(shipped_path(track.name, params.name))
        reference_s, reference = reference_lap_s(args.expert_log, line.lap_time_s)
        md, curve = write_summary(cfg, args.out, logs, reference_s, reference, args.against)
    except (PopulationError, EffectsError) as exc:
        raise CliError(str(exc)) from None
    print(md.read_text(encoding="utf-8").split("## Instructions")[0].rstrip())
    print(f"\nwritten    {md}, {Path(args.out) / 'laps.csv'}, {Path(args.out) / 'laps.png'}; "
          f"logs in {Path(args.out) / 'logs'}")
    return 0


def _study(args: argparse.Namespace) -> int:
    from study.protocol import StudyError, load_study

    try:
        cfg = load_study(args.config)
    except StudyError as exc:
        raise CliError(str(exc)) from None
    return _conduct(cfg, Path(args.out), args.workers, args.ray)


def _demo(args: argparse.Namespace) -> int:
    from study.coaching import shipped_coach
    from study.protocol import StudyError, bundled_studies, load_study

    if shipped_coach() is None:
        raise CliError("demo: no coach checkpoint shipped in assets/coach (reinstall trackcoach)")
    try:
        cfg = load_study(bundled_studies()["demo"])
    except StudyError as exc:
        raise CliError(str(exc)) from None
    return _conduct(cfg, Path(args.out), args.workers, False)


def _conduct(cfg, out: Path, workers: int | None, ray: bool) -> int:
    """Drive a study into ``out`` (resuming), read its logs, write its report and say where."""
    import time

    from tqdm import tqdm

    from sim.logs.schema import software_version
    from study.outcomes import read_trials
    from study.protocol import StudyError
    from study.report import write_report
    from study.runner import prepare, run_study

    try:
        prepare(cfg, out)  # another study's folder is refused before anything is driven
        started = time.perf_counter()
        with tqdm(total=cfg.subjects * cfg.laps, desc=f"study {cfg.name}", unit="lap") as bar:
            logs = run_study(cfg, out, workers=workers, backend="ray" if ray else "process",
                             progress=bar.update)
            bar.update(max(0, bar.total - bar.n))  # a session's last lap ends the drive
        wall_s = time.perf_counter() - started
        trials = read_trials(cfg, logs)
        md, results = write_report(cfg, trials, out / "report", software_version(), wall_s)
    except StudyError as exc:
        raise CliError(str(exc)) from None
    print(f"study      {cfg.name}: {cfg.subjects} subjects, {cfg.laps} laps each, "
          f"{wall_s:.0f} s")
    for (group, outcome, phase), c in results.items():
        print(f"{group:>10s} {phase:9s} {outcome:14s} "
              f"{c.difference:+.4f} [{c.ci_low:+.4f}, {c.ci_high:+.4f}] vs {cfg.control}, "
              f"g {c.hedges_g:+.2f}, p {c.permutation_p:.3f}")
    print(f"report     {md} and {md.with_suffix('.html')}")
    print(f"review     trackcoach view {out / 'logs'}/*.mcap")
    return 0


def _train_config(args: argparse.Namespace):
    from coach.model import ModelConfig
    from coach.train import TrainConfig

    try:
        return TrainConfig(tasks=args.tasks, labelled_fraction=args.labelled_fraction,
                           labelled_count=args.labelled_count, seed=args.seed,
                           epochs=args.epochs, threads=args.threads,
                           model=ModelConfig(encoder=args.encoder)).validate()
    except ValueError as exc:
        raise CliError(str(exc)) from None


def _data_dirs(paths: list[str]) -> list[str]:
    from study.dataset import DatasetError, read_manifest

    for d in paths:
        try:
            read_manifest(d)
        except DatasetError as exc:
            raise CliError(str(exc)) from None
    return paths


def _train(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from coach.checkpoint import manifest_digest, save_checkpoint
    from study.training import load_windows, train_and_evaluate

    cfg = _train_config(args)
    dirs = _data_dirs(args.data)
    out = Path(args.out)
    if (out / "config.json").exists() and not args.force:
        raise CliError(f"{out}: holds a checkpoint already (--force replaces it)")
    data = load_windows(dirs)
    with tqdm(total=cfg.epochs, desc=f"training {cfg.tasks}", unit="epoch") as bar:
        def progress(epoch, record):
            bar.update(1)
            bar.set_postfix({k[4:]: f"{v:.3f}" for k, v in record.items()
                             if k.startswith("val_")})
        try:
            result, evaluation = train_and_evaluate(data, cfg, progress)
        except ValueError as exc:
            raise CliError(str(exc)) from None
    save_checkpoint(result, out, manifest_digest(dirs), metrics=evaluation.to_dict())
    c, b = evaluation.coach, evaluation.baseline
    print(f"trained    {cfg.tasks} on {result.split.train.size} windows "
          f"({result.labelled_train.size} labelled) of {data.count}, best epoch "
          f"{result.best_epoch}, {result.seconds:.0f} s")
    print(f"held out   {len(evaluation.drivers)} drivers, {c.windows} labelled windows: "
          f"weighted F1 {c.weighted_f1:.3f}, Hamming loss {c.hamming_loss:.3f} (weighted random "
          f"{b.weighted_f1:.3f}, {b.hamming_loss:.3f}); trajectory min ADE "
          f"{evaluation.min_ade_m:.2f} m")
    print(f"checkpoint {out}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    dirs = _data_dirs(args.data)
    if args.table3:
        from tqdm import tqdm

        from study.training import TABLE3_SIZES, TABLE3_TASKS, table3

        if not args.out:
            raise CliError("--table3 needs --out (the folder for table3.md and table3.json)")
        total = len(TABLE3_TASKS) * len(TABLE3_SIZES) * args.seeds
        with tqdm(total=total, desc="Table 3", unit="run") as bar:
            md, js = table3(dirs, args.out, seeds=args.seeds, workers=args.workers,
                            base=_train_config(args), progress=lambda run: bar.update(1))
        print(md.read_text(encoding="utf-8"))
        print(f"written    {md}, {js}")
        return 0
    from coach.evaluate import evaluate
    from coach.instructions import CATEGORIES
    from coach.checkpoint import CheckpointError, load_checkpoint
    from study.training import load_windows

    if not args.checkpoint:
        raise CliError("evaluate needs --checkpoint DIR (or --table3)")
    try:
        ckpt = load_checkpoint(args.checkpoint)
    except CheckpointError as exc:
        raise CliError(str(exc)) from None
    data = load_windows(dirs)
    held_out = ckpt.config["training"]["test_drivers"]
    idx = np.flatnonzero(np.isin(data.driver, held_out))
    if idx.size == 0:
        raise CliError(f"{args.checkpoint}: none of its held-out drivers is in {', '.join(dirs)}")
    train_idx = np.flatnonzero(~np.isin(data.driver, held_out) & data.labelled)
    prevalence = data.labels[train_idx].mean(axis=0)
    ev = evaluate(ckpt.net, ckpt.norm, ckpt.threshold, data, idx, prevalence)
    print(f"held out   {len(ev.drivers)} drivers, {ev.coach.windows} labelled windows")
    print(f"coach      weighted F1 {ev.coach.weighted_f1:.3f}, Hamming loss "
          f"{ev.coach.hamming_loss:.3f}; per class " + ", ".join(
              f"{c} {f:.2f}" for c, f in zip(CATEGORIES, ev.coach.per_class_f1)))
    print(f"baseline   weighted random: weighted F1 {ev.baseline.weighted_f1:.3f}, Hamming loss "
          f"{ev.baseline.hamming_loss:.3f}")
    print(f"auxiliary  trajectory min ADE {ev.min_ade_m:.2f} m; skill RMSE " +
          ", ".join(f"{v:.3f}" for v in ev.skill_rmse))
    if args.out:
        Path(args.out).write_text(json.dumps(ev.to_dict(), indent=1) + "\n", encoding="utf-8")
    return 0


def _bench_coach(args: argparse.Namespace) -> int:
    from study.bench import bench_coach

    print(bench_coach(args.checkpoint))
    return 0


def _bench_sim(args: argparse.Namespace) -> int:
    from study.bench import bench_sim

    print(bench_sim(seconds=args.seconds, batch=args.batch))
    return 0


def _bench_expert(args: argparse.Namespace) -> int:
    from study.bench import bench_expert

    print(bench_expert(args.track, args.seconds))
    return 0


def _bench_study(args: argparse.Namespace) -> int:
    from study.bench import bench_study
    from study.protocol import StudyError

    try:
        print(bench_study(args.config, args.workers, args.out))
    except StudyError as exc:
        raise CliError(str(exc)) from None
    return 0


def _view(args: argparse.Namespace) -> int:
    import time

    from study.replay import ParallelRead, ReplayError, check_logs, session_from

    started_s = time.perf_counter()
    try:
        paths = check_logs(args.logs)
        # the first log's states are read in a second process while this one imports the
        # track, MuJoCo and viser: on two cores that saves a second of the open time
        reading = ParallelRead(paths[0])
        from study.viewer import ViewerConfig, serve

        first = session_from(reading.result())
        serve(paths, ViewerConfig(host=args.host, port=args.port), first=first,
              started_s=started_s)
    except ReplayError as exc:
        raise CliError(str(exc)) from None
    return 0


def _bench_view(args: argparse.Namespace) -> int:
    from study.bench import bench_view
    from study.replay import ReplayError

    try:
        print(bench_view(args.log, args.repeats))
    except ReplayError as exc:
        raise CliError(str(exc)) from None
    return 0


def _bench_raceline(args: argparse.Namespace) -> int:
    from study.bench import bench_raceline

    print(bench_raceline(args.track, args.ds))
    return 0


def _bundled_study_names() -> list[str]:
    from study.protocol import bundled_studies

    return list(bundled_studies())


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="trackcoach",
        description="MuJoCo vehicle-dynamics harness for computational driving coaching.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    from tracks.catalog import DEFAULT_TRACK

    track = sub.add_parser("track", help="list, show and build tracks",
                           description="List, show and build race tracks.")
    track_sub = track.add_subparsers(dest="track_command", required=True, metavar="ACTION")
    p = track_sub.add_parser("list", help="list the bundled tracks")
    p.set_defaults(func=_track_list)
    p = track_sub.add_parser("show", help="print a track's figures and write its plan view PNG")
    p.add_argument("name", nargs="?", default=DEFAULT_TRACK,
                   help="bundled track name, or path of a .toml or TUM .csv track file")
    p.add_argument("--png", help="plan view file (default: NAME.png)")
    p.set_defaults(func=_track_show)
    p = track_sub.add_parser("build", help="build a track from survey data")
    p.add_argument("name", help="track to build (thunderhill_west)")
    p.add_argument("--from", dest="source", required=True, help="folder of survey files")
    p.add_argument("--out", help="output folder (default: the bundled tracks folder)")
    p.set_defaults(func=_track_build)

    p = sub.add_parser("dataset", help="generate a trajectory data set of window shards",
                       description="Drive proxy students in sessions (shards), log them and cut "
                       "them into training windows; resumes an interrupted job.")
    p.add_argument("--out", required=True, help="data-set folder")
    p.add_argument("--track", default=DEFAULT_TRACK)
    p.add_argument("--vehicle", default="lc500")
    p.add_argument("--shards", type=int, default=10)
    p.add_argument("--students", type=int, default=4, help="students per shard")
    p.add_argument("--laps", type=int, default=3, help="laps per session")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--coach", default="none", help="none (non-interactive) or oracle (teaching)")
    p.add_argument("--stride", type=float, default=1.0, help="seconds between windows")
    p.add_argument("--gamma", type=float, default=0.0, help="the oracle's habit weight")
    p.add_argument("--expert-laps", type=int, default=0,
                   help="laps of the expert in a non-interactive set (shard 0)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: the cores)")
    p.add_argument("--ray", action="store_true",
                   help="build shards as tasks on a local Ray instance (the optional extra ray)")
    p.set_defaults(func=_dataset)

    def training_options(p):
        p.add_argument("--data", nargs="+", required=True, help="data-set folders (a teaching "
                       "set, and non-interactive sets for the auxiliary tasks)")
        p.add_argument("--tasks", default="AST", help="task set: A, AT, AS or AST")
        p.add_argument("--labelled-fraction", type=float, default=1.0,
                       help="share of the labelled training windows that keep their labels")
        p.add_argument("--labelled-count", type=int, default=None,
                       help="keep exactly this many labelled windows instead")
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--epochs", type=int, default=40, help="most epochs (early stopping)")
        p.add_argument("--encoder", default="lstm", help="trajectory encoder: lstm or "
                       "transformer")
        p.add_argument("--threads", type=int, default=2, help="torch threads")

    p = sub.add_parser("train", help="train the coach (multi-task imitation learning)",
                       description="Train the coach on data sets, judge it on held-out drivers "
                       "and write a checkpoint (safetensors weights and a JSON config).")
    training_options(p)
    p.add_argument("--out", required=True, help="checkpoint folder")
    p.add_argument("--force", action="store_true", help="replace a checkpoint already there")
    p.set_defaults(func=_train)

    p = sub.add_parser("evaluate", help="judge a coach on held-out drivers, or run Table 3",
                       description="Hamming loss and weighted F1 of a checkpoint on its held-out "
                       "drivers beside the weighted-random baseline; with --table3, the paper's "
                       "Table 3 (tasks A, AT, AST by labelled-data size, over seeds).")
    training_options(p)
    p.add_argument("--checkpoint", help="checkpoint folder to judge")
    p.add_argument("--table3", action="store_true", help="train and judge every cell of Table 3")
    p.add_argument("--seeds", type=int, default=5, help="seeds per Table 3 cell")
    p.add_argument("--workers", type=int, default=None, help="processes for Table 3")
    p.add_argument("--out", help="Table 3 folder, or a JSON file for one checkpoint's scores")
    p.set_defaults(func=_evaluate)

    p = sub.add_parser("population", help="drive a sampled population of students and "
                       "summarise their laps (histogram, practice curve)",
                       description="Sample students from the proxy population, drive them "
                       "together (logging each one's session as MCAP), and write laps.csv, "
                       "population.md and laps.png.")
    p.add_argument("--out", required=True, help="folder for the logs and the summary")
    p.add_argument("--track", default=DEFAULT_TRACK)
    p.add_argument("--vehicle", default="lc500")
    p.add_argument("--students", type=int, default=8)
    p.add_argument("--laps", type=int, default=13, help="laps each, lap 0 from a standing start")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--coach", default="none", help="none or oracle")
    p.add_argument("--gamma", type=float, default=0.0, help="the oracle's habit weight")
    p.add_argument("--expert-log", help="an expert's MCAP log: its best flying lap is the "
                   "reference (default: the racing line's lap time)")
    p.add_argument("--against", help="the uncoached run of the same population (its folder): "
                   "the summary then says what each instruction changed")
    p.add_argument("--workers", type=int, default=None, help="processes (default: the cores)")
    p.set_defaults(func=_population)

    p = sub.add_parser("study", help="run a between-subjects coaching study and write its report",
                       description="Sample the study file's subjects, drive each group's "
                       "sessions (practice, training with the group's coach, retention) over "
                       "the cores, one MCAP log per subject in OUT/logs, then write "
                       "OUT/report/report.md and report.html. A killed study resumes.")
    p.add_argument("--config", required=True,
                   help="the study file (TOML), or a bundled study: " +
                   ", ".join(_bundled_study_names()))
    p.add_argument("--out", required=True, help="the study's folder")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: cores)")
    p.add_argument("--ray", action="store_true",
                   help="drive the batches as tasks on a local Ray instance (the extra ray)")
    p.set_defaults(func=_study)

    p = sub.add_parser("demo", help="the main job: a small coaching study on the default track",
                       description="A small study on Thunderhill West with the LC500, the "
                       "shipped racing line and the shipped coach checkpoint (3 subjects "
                       "coached by the model against 3 uncoached, 8 laps each), its report, "
                       "and the command to review its logs.")
    p.add_argument("--out", default="out/demo", help="the study's folder (default out/demo)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: cores)")
    p.set_defaults(func=_demo)

    p = sub.add_parser("drive", help="drive a scripted manoeuvre and write an MCAP log",
                       description="Drive one car with a scripted driver; write an MCAP log.")
    p.add_argument("--track", default=DEFAULT_TRACK, help="bundled track or track file")
    p.add_argument("--vehicle", default="lc500", help="bundled vehicle or parameter file")
    p.add_argument("--driver", choices=DRIVERS, default="path_follower")
    p.add_argument("--scenario", help="drive a validation scenario instead (accel, top_speed, "
                   "skidpad, braking, step_steer, rest, lap), on its own ground, and measure it")
    p.add_argument("--speed", type=float, default=25.0,
                   help="speed for the driver, m/s (path follower cap, braking entry, step steer)")
    p.add_argument("--duration", type=float, default=300.0, help="longest run, s")
    p.add_argument("--laps", type=int, default=None, help="stop after this many laps")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--profile", default="intermediate",
                   help="the human proxy's profile (novice, intermediate, advanced)")
    p.add_argument("--coach", default="none",
                   help="who teaches the human proxy: none, oracle, model:CHECKPOINT or "
                   "placebo:CHECKPOINT (random categories when the model would speak)")
    p.add_argument("--out", required=True, help="MCAP log to write")
    p.set_defaults(func=_drive)

    p = sub.add_parser("raceline", help="solve the minimum-time racing line of a track",
                       description="Solve the minimum-time lap (CasADi, IPOPT) from a cold "
                                   "start; write the racing-line CSV and a PNG by speed.")
    p.add_argument("--track", default=DEFAULT_TRACK, help="bundled track or track file")
    p.add_argument("--vehicle", default="lc500", help="bundled vehicle or parameter file")
    p.add_argument("--ds", type=float, default=2.5, help="station spacing, m")
    p.add_argument("--out", help="racing-line CSV (default: out/TRACK_VEHICLE.csv)")
    p.add_argument("--png", help="figure (default: beside the CSV)")
    p.set_defaults(func=_raceline)

    p = sub.add_parser("view", help="review logs in a browser: replay, ghost, coach, telemetry",
                       description=VIEW_DESCRIPTION)
    _view_arguments(p)

    validate = sub.add_parser("validate", help="validate models against published figures",
                              description="Validate models against published figures.")
    validate_sub = validate.add_subparsers(dest="validate_command", required=True,
                                           metavar="WHAT")
    p = validate_sub.add_parser("vehicle", help="run the vehicle scenarios and print the table")
    p.add_argument("--vehicle", default="lc500", help="bundled vehicle or parameter file")
    p.add_argument("--out", default="out/validate", help="folder for the scenario logs")
    p.add_argument("--from", dest="source",
                   help="measure the logs already in this folder instead of driving")
    p.add_argument("--only", nargs="+", metavar="SCENARIO", help="run only these scenarios")
    p.set_defaults(func=_validate_vehicle)

    bench = sub.add_parser("bench", help="measure performance budgets",
                           description="Measure the performance budgets of DESIGN.md.")
    bench_sub = bench.add_subparsers(dest="bench_command", required=True, metavar="WHAT")
    p = bench_sub.add_parser("sim", help="simulation cost and real-time factors")
    p.add_argument("--seconds", type=float, default=5.0, help="simulated time per measurement")
    p.add_argument("--batch", type=int, default=64, help="cars in the batch measurement")
    p.set_defaults(func=_bench_sim)
    p = bench_sub.add_parser("raceline", help="cold-start racing-line solve time")
    p.add_argument("--track", default=DEFAULT_TRACK, help="bundled track or track file")
    p.add_argument("--ds", type=float, default=2.5, help="station spacing, m")
    p.set_defaults(func=_bench_raceline)
    p = bench_sub.add_parser("coach", help="online decision latency and batched inference")
    p.add_argument("--checkpoint", help="checkpoint (default: the shipped coach, else an "
                   "untrained network of the default architecture)")
    p.set_defaults(func=_bench_coach)

    p = bench_sub.add_parser("expert", help="closed-loop NMPC solve times")
    p.add_argument("--track", default=DEFAULT_TRACK, help="bundled track with a shipped line")
    p.add_argument("--seconds", type=float, default=40.0, help="simulated time")
    p.set_defaults(func=_bench_expert)
    p = bench_sub.add_parser("view", help="time for the viewer to open a log (budget 3 s for a "
                                          "12-lap session)")
    p.add_argument("log", help="the MCAP log to open (a study's subject log has 12 laps)")
    p.add_argument("--repeats", type=int, default=3, help="openings to time (default 3)")
    p.set_defaults(func=_bench_view)
    p = bench_sub.add_parser("study", help="the default study end to end (budget 10 minutes)")
    p.add_argument("--config", default="paper", help="study file or bundled study (default paper)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--out", help="keep the study's folder here (default: a temporary one)")
    p.set_defaults(func=_bench_study)
    return parser


def _user_errors() -> tuple[type[Exception], ...]:
    """The errors that are the user's input, reported in one line. An error class of a module
    that was never imported is not looked up: the command cannot have raised it, and importing
    it costs ``view`` its open time."""
    errors = [ParameterError, LogFileError, CliError]
    for module, name in (("tracks.errors", "TrackFileError"),
                         ("tracks.racing_line", "RacelineError"),
                         ("study.validate", "ScenarioLogError")):
        if module in sys.modules:
            errors.append(getattr(sys.modules[module], name))
    return tuple(errors)


def _view_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("logs", nargs="+", help="MCAP logs (a study's: DIR/logs/*.mcap)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080; the next free "
                                                           "one if it is taken)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1, this machine only)")
    p.set_defaults(func=_view)


VIEW_DESCRIPTION = ("Serve a browser viewer of MCAP logs and print its address. The first log is "
                    "replayed; the others can be chosen, or raced as a ghost (the second one is, "
                    "at start). Only the logs named here are served.")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["view"]:
        # the viewer's open time: its own parser, so that building every command's (which
        # imports the track stack for defaults) does not delay it
        parser = argparse.ArgumentParser(prog="trackcoach view", description=VIEW_DESCRIPTION)
        _view_arguments(parser)
        args = parser.parse_args(argv[1:])
    else:
        args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except _user_errors() as exc:
        print(f"trackcoach: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:  # a path that cannot be written or read: the file and the reason
        print(f"trackcoach: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
