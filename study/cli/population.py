"""``trackcoach population``: a sampled population of students driven together and logged, and its summary (histogram, practice curve, what each instruction changed)."""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict
from pathlib import Path

from study.cli.options import CliError, add_options, config_from
from study.experiment.population import PopulationConfig


def configure(name: str, parser: argparse.ArgumentParser) -> None:
    parser.description = ("Sample students from the proxy population, drive them together "
                          "(logging each one's session as MCAP), and write laps.csv, "
                          "population.md and laps.png.")
    parser.add_argument("--out", required=True, help="folder for the logs and the summary")
    add_options(parser, PopulationConfig, ["track", "vehicle", "students", "laps", "seed",
                                           "coach", "gamma", "accuracy", "skill_low",
                                           "skill_high"])
    parser.add_argument("--expert-log", help="an expert's MCAP log: its best flying lap is the "
                        "reference (default: the racing line's lap time)")
    parser.add_argument("--against", help="the uncoached run of the same population (its "
                        "folder): the summary then says what each instruction changed")
    parser.add_argument("--workers", type=int, default=None,
                        help="processes (default: the cores)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from study.analysis.instruction_effects import EffectsError, check_against
    from study.analysis.population_summary import reference_lap_s, write_summary
    from study.experiment.population import PopulationError, drive_population, prepare
    from study.experiment.session import resolve_line
    from tracks.racing_line import read_raceline_csv

    cfg = config_from(PopulationConfig, args)
    try:
        cfg.validate()
        if args.expert_log:
            reference_lap_s(args.expert_log, 0.0)  # a bad reference log fails before the drive
        if args.against:
            check_against(asdict(cfg), args.against)
        prepare(cfg, args.out)  # another run's folder is refused before the progress bar
        line_path = resolve_line(cfg.track, cfg.vehicle,
                                 on_solve=lambda m: print(m, file=sys.stderr, flush=True))
        with tqdm(total=cfg.students * cfg.laps, desc="laps", unit="lap") as bar:
            logs = drive_population(cfg, args.out, workers=args.workers, progress=bar.update,
                                    line=line_path)
            bar.update(bar.total - bar.n)  # a session's last lap ends the drive, uncounted
        line = read_raceline_csv(line_path)
        reference_s, reference = reference_lap_s(args.expert_log, line.lap_time_s)
        md, curve = write_summary(cfg, args.out, logs, reference_s, reference, args.against)
    except (PopulationError, EffectsError) as exc:
        raise CliError(str(exc)) from None
    print(md.read_text(encoding="utf-8").split("## Instructions")[0].rstrip())
    print(f"\nwritten    {md}, {Path(args.out) / 'laps.csv'}, {Path(args.out) / 'laps.png'}; "
          f"logs in {Path(args.out) / 'logs'}")
    return 0
