"""``trackcoach evaluate``: a checkpoint scored again on its held-out drivers beside the weighted-random baseline, or the paper's Tables 3 and 1, or the trees' table."""

from __future__ import annotations

import argparse
import json

import numpy as np

from study.cli.options import CliError
from study.cli.train import data_dirs, print_ceilings, train_config, training_options


def configure(name: str, parser: argparse.ArgumentParser) -> None:
    parser.description = ("Hamming loss and weighted F1 of a checkpoint on its held-out drivers "
                          "beside the weighted-random baseline; with --table3, the paper's "
                          "Table 3 (tasks A, AS, AT, AST by labelled-data size, over seeds and "
                          "driver splits, on the spoken and the applicable label).")
    training_options(parser)
    parser.add_argument("--checkpoint", help="checkpoint folder to judge")
    parser.add_argument("--table3", action="store_true",
                        help="train and judge every cell of Table 3")
    parser.add_argument("--table1", action="store_true",
                        help="the paper's gamma table (its Table 1): teachers of gamma 0, 0.1, "
                             "0.9 and 1 replayed on the kept logs, by auxiliary unlabelled data "
                             "and task set")
    parser.add_argument("--trees", action="store_true",
                        help="gradient-boosted trees on each label, from the past alone and with "
                             "the future, over --splits driver splits, beside the network's "
                             "Table 3 where --out holds it")
    parser.add_argument("--seeds", type=int, default=None,
                        help="seeds per cell (Table 3: 5 on each split; Table 1: 3)")
    parser.add_argument("--splits", type=int, default=3,
                        help="driver splits per Table 3 cell or of the trees (split seeds 0, "
                             "1, ...)")
    parser.add_argument("--workers", type=int, default=None,
                        help="processes for Table 3, Table 1 or the trees")
    parser.add_argument("--out", help="Table 3 folder, or a JSON file for one checkpoint's "
                                      "scores")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    dirs = data_dirs(args.data)
    if args.table3:
        return _table3(args, dirs)
    if args.table1:
        return _table1(args, dirs)
    if args.trees:
        return _trees(args, dirs)
    from coach.checkpoint import CheckpointError, load_checkpoint
    from coach.datasets import dataset_targets, load_windows
    from coach.targets import record_difference, target_arrays
    from coach.evaluate import evaluate
    from coach.instructions import CATEGORIES
    from tracks.files import atomic_write_text

    if not args.checkpoint:
        raise CliError("evaluate needs --checkpoint DIR (or --table3)")
    try:
        ckpt = load_checkpoint(args.checkpoint)
    except CheckpointError as exc:
        raise CliError(str(exc)) from None
    held = ckpt.config["target"]
    differs = record_difference({k: v for k, v in held.items() if k not in ("name", "soft")},
                                dataset_targets(dirs)[held["name"]])
    if differs:
        raise CliError(f"{args.checkpoint}/config.json: target.{differs} (the {held['name']} "
                       f"label of {', '.join(dirs)})")
    data = load_windows(dirs)
    held_out = ckpt.config["training"]["test_drivers"]
    idx = np.flatnonzero(np.isin(data.driver, held_out))
    if idx.size == 0:
        raise CliError(f"{args.checkpoint}: none of its held-out drivers is in {', '.join(dirs)}")
    labels, has = target_arrays(data, held["name"])
    train_idx = np.flatnonzero(~np.isin(data.driver, held_out) & has)
    prevalence = labels[train_idx].mean(axis=0)
    try:
        ev = evaluate(ckpt.net, ckpt.norm, ckpt.threshold, ckpt.class_weights, data, idx,
                      prevalence, target=held["name"])
    except ValueError as exc:
        raise CliError(f"{args.checkpoint}: {exc}") from None
    print(f"held out   {len(ev.drivers)} drivers, {ev.coach.windows} windows with the "
          f"{held['name']} label")
    print(f"coach      weighted F1 {ev.coach.weighted_f1:.3f}, Hamming loss "
          f"{ev.coach.hamming_loss:.3f}; per class " + ", ".join(
              f"{c} {f:.2f}" for c, f in zip(CATEGORIES, ev.coach.per_class_f1)))
    print(f"baseline   weighted random: weighted F1 {ev.baseline.weighted_f1:.3f}, Hamming loss "
          f"{ev.baseline.hamming_loss:.3f}")
    print("calibrated expected calibration error per class: " + ", ".join(
        f"{c} {e:.3f}" for c, e in zip(CATEGORIES, ev.calibration_error)))
    from study.experiment.training import replica_ceiling

    try:
        ceiling = replica_ceiling(data, dirs, held_out)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    print_ceilings(ceiling, ev.coach.weighted_f1, held["name"], "the same drivers' logged "
                   "states")
    print(f"auxiliary  trajectory min ADE {ev.min_ade_m:.2f} m; skill RMSE " +
          ", ".join(f"{v:.3f}" for v in ev.skill_rmse))
    if args.out:
        out = {**ev.to_dict(), "target": held,
               **({"replica_ceiling": {k: v.to_dict() for k, v in ceiling.items()}}
                  if ceiling else {})}
        atomic_write_text(args.out, json.dumps(out, indent=1) + "\n")
    return 0


def _table3(args: argparse.Namespace, dirs: list[str]) -> int:
    from tqdm import tqdm

    from coach.targets import TARGETS
    from study.experiment.training import TABLE3_SIZES, TABLE3_TASKS, table3

    if not args.out:
        raise CliError("--table3 needs --out (the folder for table3.md and table3.json)")
    seeds = 5 if args.seeds is None else args.seeds
    if seeds < 1 or args.splits < 1:
        raise CliError(f"--seeds {seeds} --splits {args.splits}: each must be at least 1")
    total = len(TABLE3_TASKS) * len(TABLE3_SIZES) * seeds * args.splits * len(TARGETS)
    with tqdm(total=total, desc="Table 3", unit="run") as bar:
        return _write_table(args, lambda command: table3(
            dirs, args.out, seeds=seeds, splits=args.splits, targets=TARGETS,
            workers=args.workers, base=train_config(args),
            progress=lambda run: bar.update(1), command=command))


def _table1(args: argparse.Namespace, dirs: list[str]) -> int:
    from tqdm import tqdm

    from study.experiment.gamma_table import (AUXILIARY_MULTIPLES, GAMMAS, TABLE1_TASKS,
                                              table1)

    if not args.out:
        raise CliError("--table1 needs --out (the folder for table1.md and table1.json)")
    seeds = 3 if args.seeds is None else args.seeds
    if seeds < 1:
        raise CliError(f"--seeds {seeds}: must be at least 1")
    total = len(GAMMAS) * len(AUXILIARY_MULTIPLES) * len(TABLE1_TASKS) * seeds
    with tqdm(total=total, desc="Table 1", unit="run") as bar:
        return _write_table(args, lambda command: table1(
            dirs, args.out, seeds=seeds, workers=args.workers, base=train_config(args),
            progress=lambda run: bar.update(1), command=command))


def _trees(args: argparse.Namespace, dirs: list[str]) -> int:
    from study.experiment.trees_table import trees_table

    if not args.out:
        raise CliError("--trees needs --out (the folder for trees.md and trees.json)")
    if args.splits < 1:
        raise CliError(f"--splits {args.splits}: must be at least 1")
    return _write_table(args, lambda command: trees_table(
        dirs, args.out, splits=args.splits, workers=args.workers, command=command))


def _write_table(args: argparse.Namespace, make) -> int:
    """Make a results table by ``make(command)`` (the command line it records), print its
    markdown and where it went; a ``ValueError`` is the one-line error."""
    import shlex

    command = "trackcoach " + " ".join(shlex.quote(a) for a in args.command_line)
    try:
        md, js = make(command)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    print(md.read_text(encoding="utf-8"))
    print(f"written    {md}, {js}")
    return 0
