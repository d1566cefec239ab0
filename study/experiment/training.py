"""Training experiments on data sets: one coach trained and judged, its speaking rule fitted on replayed sessions, and the paper's Table 3 (tasks by labelled-data size, over seeds).

A trained coach's per-category offsets (``coach.replay``) are fitted on the kept session logs of
its validation drivers and judged on those of its test drivers (``fit_speaking``).

Table 3 trains task sets A, AT and AST with 100%, 50% and 20% of the labelled training windows and
with 20 labelled examples, each over several seeds (the seed draws the labelled subset, the
initial weights and the batches; the driver split stays fixed, so every cell is judged on the same
held-out students), and reports the held-out Hamming loss and weighted F1 as mean and standard
deviation, beside the weighted-random baseline. The trainings run in parallel processes, one torch
thread each.
"""

from __future__ import annotations

import dataclasses
import json
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from coach.datasets import load_windows, manifest_digest
from tracks.files import atomic_write_text

TABLE3_TASKS = ("A", "AT", "AST")
TABLE3_SIZES = (("100%", 1.0, None), ("50%", 0.5, None), ("20%", 0.2, None),
                ("20 examples", 1.0, 20))


def train_and_evaluate(data, cfg, progress=None):
    """Train one coach and judge it on its held-out drivers; returns (result, evaluation)."""
    from coach.evaluate import evaluate
    from coach.train import train

    from coach.targets import target_arrays

    result = train(data, cfg, progress=progress)
    labels, _ = target_arrays(data, cfg.target)
    prevalence = labels[result.labelled_train].mean(axis=0)
    evaluation = evaluate(result.net, result.norm, result.thresholds, result.pos_weight, data,
                          result.split.test, prevalence, seed=cfg.seed, target=cfg.target)
    return result, evaluation


def fit_speaking(result, data, directories: list[str | Path]) -> tuple[dict | None, dict]:
    """The speaking rule of a trained coach (``TrainResult``) for its checkpoint: the oracle's rule
    with its bar step and per-category offsets fitted on the validation drivers' kept session
    logs replayed at 10 Hz (``coach.replay.fit_rule``), and the comparison with the oracle on
    them and on the test drivers' (the checkpoint's metrics). (None, {}) where the data sets
    kept no logs of the validation drivers."""
    from coach.checkpoint import Checkpoint
    from coach.datasets import read_manifest, session_logs
    from coach.online import coach_rule
    from coach.replay import compare, fit_rule, replay_session
    from study.experiment.session import resolve_line
    from tracks.catalog import load_track
    from tracks.racing_line import read_raceline_csv

    logs = session_logs(directories)
    driver = np.asarray(data.driver)
    groups = {part: sorted(set(driver[getattr(result.split, part)].tolist()) & set(logs))
              for part in ("validation", "test")}
    if not groups["validation"]:
        return None, {}
    worlds = {}
    for d in directories:
        config = read_manifest(d)["config"]
        worlds[(config["track"], config["vehicle"])] = None
    if len(worlds) != 1:
        raise ValueError("speaking rule: the data sets were driven on more than one track or "
                         "vehicle")
    track_name, vehicle = next(iter(worlds))
    track = load_track(track_name)
    line = read_raceline_csv(resolve_line(track_name, vehicle))
    ckpt = Checkpoint(result.net, result.norm, result.thresholds, {}, result.pos_weight)
    replays = {part: [replay_session(ckpt, logs[name], track, line, name) for name in names]
               for part, names in groups.items()}
    rule, offsets, on_validation = fit_rule(replays["validation"], coach_rule())
    metrics = {"validation": on_validation.to_dict()}
    if replays["test"]:
        metrics["test"] = compare(replays["test"], offsets, rule).to_dict()
    from coach.instructions import CATEGORIES

    speaking = {**rule.to_dict(), "offsets": dict(zip(CATEGORIES, (float(o) for o in offsets))),
                "fitted_on": groups["validation"]}
    return speaking, metrics


def replica_ceiling(data, directories: list[str | Path], drivers: list[str]) -> dict | None:
    """The teacher metrics (``coach.metrics.Scores``) a replica oracle reaches against the
    labels of ``drivers``' windows (``coach.ceiling``): what any model can reach on each label
    there, by target (``spoken``; ``applicable`` where the windows carry it). None where the
    data sets kept none of their session logs."""
    from coach.ceiling import replica
    from coach.datasets import dataset_targets, read_manifest, session_logs
    from coach.metrics import score
    from coach.targets import horizon_scores
    from coach.windows import horizon_labels
    from tracks.catalog import load_track
    from tracks.racing_line import read_raceline_csv
    from study.experiment.session import resolve_line

    logs = session_logs(directories)
    kept = [d for d in drivers if d in logs]
    if not kept:
        return None
    configs = [read_manifest(d)["config"] for d in directories]
    track_name, vehicle, gamma = configs[0]["track"], configs[0]["vehicle"], configs[0]["gamma"]
    if any((c["track"], c["vehicle"], c["gamma"]) != (track_name, vehicle, gamma)
           for c in configs):
        raise ValueError("replica ceiling: the data sets differ in track, vehicle or the "
                         "oracle's gamma")
    horizon_s = dataset_targets(directories)["applicable"]["horizon_s"]
    track = load_track(track_name)
    line = read_raceline_csv(resolve_line(track_name, vehicle))
    driver, t0 = np.asarray(data.driver), np.asarray(data.t0_s)
    has = {"spoken": np.asarray(data.labelled, dtype=bool),
           "applicable": np.asarray(data.scored, dtype=bool)}
    theirs = {"spoken": [], "applicable": []}
    ours = {"spoken": [], "applicable": []}
    for name in kept:
        again = replica(logs[name], line, track.length_m, gamma=gamma)
        idx = np.flatnonzero((driver == name) & has["spoken"])
        theirs["spoken"].append(horizon_labels(t0[idx], again.word_t_s, again.word_k))
        ours["spoken"].append(np.asarray(data.labels)[idx])
        idx = np.flatnonzero((driver == name) & has["applicable"])
        theirs["applicable"].append(horizon_scores(t0[idx], again.decision_t_s, again.scores,
                                                   horizon_s)[1])
        ours["applicable"].append(np.asarray(data.applicable)[idx])
    out = {}
    for target in theirs:
        got = np.concatenate(theirs[target])
        if got.shape[0]:
            out[target] = score(got.astype(int), np.concatenate(ours[target]))
    return out


_DATA = None


def _init_worker(directories: list[str]) -> None:
    global _DATA
    import torch

    torch.set_num_threads(1)
    _DATA = load_windows(directories)


def _cell(cfg) -> dict:
    """One Table 3 run (in a worker holding the data)."""
    result, evaluation = train_and_evaluate(_DATA, cfg)
    return {"tasks": cfg.tasks, "labelled_fraction": cfg.labelled_fraction,
            "labelled_count": cfg.labelled_count, "seed": cfg.seed,
            "labelled_windows": int(result.labelled_train.size),
            "best_epoch": result.best_epoch, "seconds": round(result.seconds, 1),
            "thresholds": [float(t) for t in result.thresholds],
            **evaluation.to_dict()}


def table3(directories: list[str | Path], out: str | Path, seeds: int = 5, workers: int | None = None,
           base=None, progress=None) -> tuple[Path, Path]:
    """Run every cell of Table 3 and write ``table3.json`` (every run) and ``table3.md``."""
    from coach.train import TrainConfig

    base = base or TrainConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [dataclasses.replace(base, tasks=tasks, labelled_fraction=fraction,
                                labelled_count=count, seed=seed, threads=1)
            for tasks in TABLE3_TASKS for _, fraction, count in TABLE3_SIZES
            for seed in range(seeds)]
    workers = max(1, min(workers or os.cpu_count() or 1, len(jobs)))
    runs = []
    with ProcessPoolExecutor(max_workers=workers, initializer=_init_worker,
                             initargs=([str(d) for d in directories],)) as pool:
        for run in pool.map(_cell, jobs):
            runs.append(run)
            if progress is not None:
                progress(run)
    record = {"data": [str(d) for d in directories], "data_digest": manifest_digest(directories),
              "seeds": seeds, "base": {k: v for k, v in dataclasses.asdict(base).items()},
              "runs": runs}
    json_path, md_path = out / "table3.json", out / "table3.md"
    atomic_write_text(json_path, json.dumps(record, indent=1) + "\n")
    atomic_write_text(md_path, table3_markdown(record))
    return md_path, json_path


def table3_markdown(record: dict) -> str:
    """The table: rows by labelled-data size, columns by task set, mean +- standard deviation
    over seeds of the held-out weighted F1 and Hamming loss."""
    runs = record["runs"]
    lines = [f"# Table 3: teacher-action prediction on held-out drivers ({record['seeds']} seeds)",
             "", f"Data: {', '.join(record['data'])} (manifest digest {record['data_digest']}).",
             "", "Weighted F1 (higher is better), mean +- standard deviation over seeds:", "",
             "| labelled data | " + " | ".join(TABLE3_TASKS) + " | weighted random |",
             "| --- |" + " --- |" * (len(TABLE3_TASKS) + 1)]

    def cell(size, tasks, metric, source="coach"):
        name, fraction, count = size
        vals = np.array([r[source][metric] for r in runs if r["tasks"] == tasks and
                         r["labelled_count"] == count and
                         (count is not None or r["labelled_fraction"] == fraction)])
        return f"{vals.mean():.3f} +- {vals.std(ddof=1) if vals.size > 1 else 0.0:.3f}" \
            if vals.size else "n/a"

    for size in TABLE3_SIZES:
        lines.append(f"| {size[0]} | " + " | ".join(cell(size, t, "weighted_f1") for t in
                                                    TABLE3_TASKS) +
                     f" | {cell(size, 'AST', 'weighted_f1', 'weighted_random')} |")
    lines += ["", "Hamming loss (lower is better):", "",
              "| labelled data | " + " | ".join(TABLE3_TASKS) + " | weighted random |",
              "| --- |" + " --- |" * (len(TABLE3_TASKS) + 1)]
    for size in TABLE3_SIZES:
        lines.append(f"| {size[0]} | " + " | ".join(cell(size, t, "hamming_loss") for t in
                                                    TABLE3_TASKS) +
                     f" | {cell(size, 'AST', 'hamming_loss', 'weighted_random')} |")
    labelled = {r["labelled_count"] or r["labelled_fraction"]: r["labelled_windows"]
                for r in runs}
    lines += ["", "Labelled training windows per size: " +
              ", ".join(f"{name} = {labelled.get(count or fraction, 'n/a')}"
                        for name, fraction, count in TABLE3_SIZES) + ".",
              f"Held-out drivers: {len(runs[0]['drivers']) if runs else 0}; windows scored per "
              f"run: {runs[0]['coach']['windows'] if runs else 0}.", ""]
    return "\n".join(lines)
