"""``trackcoach dataset``: sessions of sampled students driven, logged and cut into window shards (resuming an interrupted job)."""

from __future__ import annotations

import argparse
import sys

from study.cli.options import CliError, add_options, config_from
from study.experiment.dataset import DatasetConfig


def configure(name: str, parser: argparse.ArgumentParser) -> None:
    parser.description = ("Drive proxy students in sessions (shards), log them and cut them "
                          "into training windows; resumes an interrupted job.")
    parser.add_argument("--out", required=True, help="data-set folder")
    add_options(parser, DatasetConfig, ["track", "vehicle", "shards", "students", "laps",
                                        "seed", "coach", ("--stride", "stride_s"), "gamma",
                                        "expert_laps", ("--applicable", "applicable_s")])
    parser.add_argument("--workers", type=int, default=None,
                        help="processes (default: the cores)")
    parser.add_argument("--ray", action="store_true",
                        help="build shards as tasks on a local Ray instance (the optional "
                             "extra ray)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from coach.datasets import DatasetError
    from study.experiment.dataset import generate

    cfg = config_from(DatasetConfig, args)
    try:
        cfg.validate()
        with tqdm(total=cfg.shards, desc="shards", unit="shard") as bar:
            manifest = generate(cfg, args.out, workers=args.workers,
                                progress=lambda index, entry: bar.update(1),
                                backend="ray" if args.ray else "process",
                                on_solve=lambda m: bar.write(m, file=sys.stderr))
    except DatasetError as exc:
        raise CliError(str(exc)) from None
    print(f"data set   {args.out}: {manifest['windows']} windows in {len(manifest['shards'])} "
          f"shards ({cfg.coach} coach, seed {cfg.seed})")
    return 0
