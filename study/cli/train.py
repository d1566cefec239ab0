"""``trackcoach train``: a coach trained on data sets (multi-task imitation learning), judged on held-out drivers and written as a checkpoint."""

from __future__ import annotations

import argparse
from pathlib import Path

from study.cli.options import CliError, add_options, config_from


def training_options(parser: argparse.ArgumentParser) -> None:
    """The data sets and the training's options (``coach.train.TrainConfig``, the encoder of
    ``coach.model.ModelConfig``), shared with ``trackcoach evaluate``."""
    from coach.model import ModelConfig
    from coach.train import TrainConfig

    parser.add_argument("--data", nargs="+", required=True, help="data-set folders (a teaching "
                        "set, and non-interactive sets for the auxiliary tasks)")
    add_options(parser, TrainConfig, ["tasks", "labelled_fraction", "labelled_count", "seed",
                                      "epochs", "threads", "target", "soft_targets"])
    add_options(parser, ModelConfig, ["encoder"])


def train_config(args: argparse.Namespace):
    """The training configuration the options give, checked."""
    from coach.model import ModelConfig
    from coach.train import TrainConfig

    try:
        return config_from(TrainConfig, args, model=config_from(ModelConfig, args)).validate()
    except ValueError as exc:
        raise CliError(str(exc)) from None


def data_dirs(paths: list[str]) -> list[str]:
    """The data-set folders, each checked to be one this software can read, their labels'
    horizons the same (``coach.datasets.dataset_targets``)."""
    from coach.datasets import DatasetError, dataset_targets, read_manifest

    try:
        for d in paths:
            read_manifest(d)
        dataset_targets(paths)
    except DatasetError as exc:
        raise CliError(str(exc)) from None
    return paths


def print_ceilings(ceilings: dict | None, coach_f1: float, target: str, where: str) -> None:
    """The replica oracle's ceiling of each label (``replica_ceiling``), and the share of the
    ceiling of its own label the coach (weighted F1 ``coach_f1`` on ``target``) reaches."""
    for label, got in (ceilings or {}).items():
        reach = (f" (the coach reaches {coach_f1 / max(got.weighted_f1, 1e-9):.2f} of it)"
                 if label == target else "")
        print(f"ceiling    {label} label, a replica oracle on {where}: weighted F1 "
              f"{got.weighted_f1:.3f}, Hamming loss {got.hamming_loss:.3f}{reach}")


def configure(name: str, parser: argparse.ArgumentParser) -> None:
    parser.description = ("Train the coach on data sets, judge it on held-out drivers and "
                          "write a checkpoint (safetensors weights and a JSON config).")
    training_options(parser)
    parser.add_argument("--out", required=True, help="checkpoint folder")
    parser.add_argument("--force", action="store_true", help="replace a checkpoint already there")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from coach.checkpoint import CONFIG, save_checkpoint
    from coach.datasets import dataset_targets, load_windows, manifest_digest
    from coach.instructions import CATEGORIES
    from study.experiment.training import fit_speaking, replica_ceiling, train_and_evaluate

    cfg = train_config(args)
    dirs = data_dirs(args.data)
    out = Path(args.out)
    if (out / CONFIG).exists() and not args.force:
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
    try:
        speaking, replayed = fit_speaking(result, data, dirs)
        ceiling = replica_ceiling(data, dirs, result.split.test_drivers)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    metrics = {**evaluation.to_dict(), **({"speaking": replayed} if replayed else {}),
               **({"replica_ceiling": {k: v.to_dict() for k, v in ceiling.items()}}
                  if ceiling else {})}
    save_checkpoint(result, out, manifest_digest(dirs), metrics=metrics, speaking=speaking,
                    targets=dataset_targets(dirs))
    c, b = evaluation.coach, evaluation.baseline
    print(f"trained    {cfg.tasks} on {result.split.train.size} windows "
          f"({result.labelled_train.size} labelled) of {data.count}, best epoch "
          f"{result.best_epoch}, {result.seconds:.0f} s")
    print(f"held out   {len(evaluation.drivers)} drivers, {c.windows} windows with the "
          f"{cfg.target} label{' (soft targets)' if cfg.soft_targets else ''}: "
          f"weighted F1 {c.weighted_f1:.3f}, Hamming loss {c.hamming_loss:.3f} (weighted random "
          f"{b.weighted_f1:.3f}, {b.hamming_loss:.3f}); trajectory min ADE "
          f"{evaluation.min_ade_m:.2f} m")
    print("calibrated expected calibration error per class: " + ", ".join(
        f"{k} {e:.3f}" for k, e in zip(CATEGORIES, evaluation.calibration_error)))
    print_ceilings(ceiling, c.weighted_f1, cfg.target, "the held-out drivers' logged states")
    if speaking is None:
        print("speaking   the data sets kept no session logs of the validation drivers: the "
              "oracle's rule without offsets")
    for part, got in replayed.items():
        print(f"speaking   {part} drivers' {got['sessions']} sessions replayed at 10 Hz: "
              f"{got['words']} words (oracle {got['oracle_words']}), median interval "
              f"{got['median_interval_s']:.2f} s (oracle {got['oracle_median_interval_s']:.2f}); "
              + (f"{100 * got['right']:.1f}% of its words the oracle's judgement then; "
                 if got.get("right") is not None else "") +
              "mix " + ", ".join(f"{k} {100 * got['mix'][k]:.0f}% "
                                 f"({100 * got['oracle_mix'][k]:.0f}%)" for k in CATEGORIES))
    print(f"checkpoint {out}")
    return 0
