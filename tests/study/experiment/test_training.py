"""trackcoach train, evaluate (one checkpoint and Table 3) and drive --coach model:PATH on a data
set on disk; bad checkpoints and folders are one-line errors."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from coach.datasets import manifest_digest, new_manifest, write_manifest
from sim.logs.reader import read_log
from study.cli import main
from study.experiment.dataset import DatasetConfig
from coach.datasets import write_shard
from coach.windows import Windows
from tests.coach.test_model import _synthetic


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """A data set folder (manifest and two shards) of windows whose labels follow from them."""
    directory = tmp_path_factory.mktemp("data")
    data = _synthetic(600, drivers=10)
    n = data.count
    cfg = DatasetConfig(shards=2, coach="oracle")
    manifest = new_manifest(dataclasses.asdict(cfg), cfg.digest())
    for k, part in enumerate((slice(0, n // 2), slice(n // 2, n))):
        w = Windows(**{f.name: getattr(data, f.name)[part] for f in dataclasses.fields(Windows)})
        write_shard(w, directory, k)
        manifest["shards"][str(k)] = {"windows": w.count, "seed": [0, k], "drivers": [],
                                      "labelled": int(w.labelled.sum())}
    manifest["windows"] = n
    write_manifest(directory, manifest)
    return directory


@pytest.fixture(scope="module")
def checkpoint(dataset, tmp_path_factory) -> tuple[Path, int]:
    out = tmp_path_factory.mktemp("ckpt") / "coach"
    rc = main(["train", "--data", str(dataset), "--tasks", "AST", "--epochs", "3",
               "--threads", "1", "--out", str(out)])
    return out, rc


def test_train_writes_a_checkpoint_that_names_its_data(dataset, checkpoint, capsys) -> None:
    out, rc = checkpoint
    assert rc == 0
    config = json.loads((out / "config.json").read_text())
    assert config["data_digest"] == manifest_digest([dataset])
    assert config["training"]["tasks"] == "AST" and config["architecture"]["encoder"] == "lstm"
    assert 0.0 <= config["metrics"]["coach"]["weighted_f1"] <= 1.0
    assert (out / "model.safetensors").stat().st_size > 10_000
    capsys.readouterr()
    assert main(["train", "--data", str(dataset), "--epochs", "1", "--out", str(out)]) == 2
    assert "holds a checkpoint" in capsys.readouterr().err


def test_evaluate_scores_the_checkpoint_on_its_held_out_drivers(dataset, checkpoint, capsys,
                                                                tmp_path) -> None:
    out, _ = checkpoint
    capsys.readouterr()
    scores = tmp_path / "scores.json"
    assert main(["evaluate", "--checkpoint", str(out), "--data", str(dataset),
                 "--out", str(scores)]) == 0
    printed = capsys.readouterr().out
    assert "weighted F1" in printed and "weighted random" in printed
    held = json.loads((out / "config.json").read_text())["training"]["test_drivers"]
    assert json.loads(scores.read_text())["drivers"] == held


def test_a_bad_checkpoint_or_data_folder_is_one_line(dataset, tmp_path, capsys) -> None:
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "config.json").write_text("{not json")
    assert main(["evaluate", "--checkpoint", str(bad), "--data", str(dataset)]) == 2
    err = capsys.readouterr().err.strip()
    assert "config.json" in err and "\n" not in err
    assert main(["train", "--data", str(tmp_path), "--out", str(tmp_path / "c")]) == 2
    assert "manifest" in capsys.readouterr().err
    assert main(["train", "--data", str(dataset), "--tasks", "ST", "--out",
                 str(tmp_path / "c")]) == 2
    assert "tasks" in capsys.readouterr().err


def test_a_label_whose_horizon_differs_is_named(dataset, tmp_path, capsys) -> None:
    """Data sets trained on together must agree on their labels' horizons, and a checkpoint is
    judged only on data whose label is the one it learnt, horizon and all."""
    import shutil

    other = tmp_path / "other"
    shutil.copytree(dataset, other)
    manifest = json.loads((other / "manifest.json").read_text())
    manifest["targets"]["applicable"]["horizon_s"] = 2.0
    (other / "manifest.json").write_text(json.dumps(manifest))
    capsys.readouterr()
    assert main(["train", "--data", str(dataset), str(other), "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip()
    assert "targets.applicable.horizon_s is 2.0" in err and "\n" not in err
    applicable = tmp_path / "applicable"
    assert main(["train", "--data", str(dataset), "--tasks", "A", "--target", "applicable",
                 "--epochs", "1", "--threads", "1", "--out", str(applicable)]) == 0
    config = json.loads((applicable / "config.json").read_text())
    assert config["target"] == {"name": "applicable", "soft": False, "horizon_s": 1.0,
                                "score": 0.5}
    capsys.readouterr()
    assert main(["evaluate", "--checkpoint", str(applicable), "--data", str(dataset)]) == 0
    assert "with the applicable label" in capsys.readouterr().out
    assert main(["evaluate", "--checkpoint", str(applicable), "--data", str(other)]) == 2
    err = capsys.readouterr().err.strip()
    assert "target.horizon_s is 1.0, expected 2.0" in err and "config.json" in err
    del manifest["targets"]
    (other / "manifest.json").write_text(json.dumps(manifest))
    assert main(["train", "--data", str(other), "--out", str(tmp_path / "d")]) == 2
    assert "targets: missing" in capsys.readouterr().err


@pytest.mark.slow
def test_table3_runs_every_cell_and_writes_markdown_and_json(dataset, tmp_path) -> None:
    out = tmp_path / "t3"
    assert main(["evaluate", "--table3", "--data", str(dataset), "--seeds", "2", "--splits", "2",
                 "--epochs", "2", "--workers", "2", "--out", str(out)]) == 0
    record = json.loads((out / "table3.json").read_text())
    # tasks by sizes by seeds by splits by labels
    assert len(record["runs"]) == 4 * 4 * 2 * 2 * 2
    assert {r["labelled_windows"] for r in record["runs"] if r["labelled_count"] == 20} == {20}
    assert {(r["target"], r["split_seed"]) for r in record["runs"]} == {
        (t, k) for t in ("spoken", "applicable") for k in (0, 1)}
    # every split is judged on its own held-out drivers
    held = {r["split_seed"]: tuple(r["drivers"]) for r in record["runs"]}
    assert held[0] != held[1]
    assert record["command"].startswith("trackcoach evaluate --table3") and record["wall_s"] > 0
    assert record["recipes"][0]["coach"] == "oracle"
    # the paired gains in the JSON are the ones the markdown prints
    from study.experiment.training import TABLE3_SIZES, paired_gain
    assert record["gains"]["spoken"]["20%"]["AST"] == paired_gain(
        record["runs"], "spoken", TABLE3_SIZES[2], "AST")
    # run again, it resumes from its journal: nothing left to train, the same runs
    journal = (out / "runs.jsonl").read_text()
    assert main(["evaluate", "--table3", "--data", str(dataset), "--seeds", "2", "--splits", "2",
                 "--epochs", "2", "--workers", "2", "--out", str(out)]) == 0
    assert json.loads((out / "table3.json").read_text())["runs"] == record["runs"]
    assert (out / "runs.jsonl").read_text().count('"run"') == journal.count('"run"')
    # another training base is another table: refused
    assert main(["evaluate", "--table3", "--data", str(dataset), "--seeds", "2", "--splits", "2",
                 "--epochs", "3", "--workers", "2", "--out", str(out)]) == 2
    md = (out / "table3.md").read_text()
    for row in ("| 100% |", "| 50% |", "| 20% |", "| 20 examples |", "## The spoken label",
                "## The applicable label (horizon 1 s)", "| A | AS | AT | AST |"):
        assert row in md
    assert "+-" in md and "weighted random" in md


@pytest.mark.slow
def test_the_trees_table_fits_each_label_with_and_without_the_future(dataset, tmp_path,
                                                                     capsys) -> None:
    out = tmp_path / "trees"
    assert main(["evaluate", "--trees", "--data", str(dataset), "--splits", "1", "--workers",
                 "2", "--out", str(out)]) == 0
    record = json.loads((out / "trees.json").read_text())
    assert {(f["target"], f["with_future"]) for f in record["fits"]} == {
        (t, w) for t in ("spoken", "applicable") for w in (False, True)}
    assert record["command"].startswith("trackcoach evaluate --trees") and record["commit"]
    md = (out / "trees.md").read_text()
    for row in ("## The spoken label", "## The applicable label", "| trees, past |",
                "| trees, past and future |"):
        assert row in md
    assert main(["evaluate", "--trees", "--data", str(dataset)]) == 2
    assert "--trees needs --out" in capsys.readouterr().err


@pytest.mark.slow
def test_drive_with_the_model_coach_logs_its_instructions(checkpoint, tmp_path) -> None:
    out, _ = checkpoint
    log = tmp_path / "coached.mcap"
    assert main(["drive", "--driver", "human", "--coach", f"model:{out}", "--duration", "8",
                 "--out", str(log)]) == 0
    run = read_log(log)
    assert run.metadata["coach"] == f"model:{out}"
    spoken = run.topics.get("/coach/instruction")
    if spoken is not None:
        assert set(spoken["source"].tolist()) == {"model"}
        assert np.all(spoken["t"] >= 3.9 - 1e-9)  # only once it has 4 s of history
    assert main(["drive", "--driver", "human", "--coach", "model:/nonexistent",
                 "--duration", "1", "--out", str(tmp_path / "x.mcap")]) == 2


@pytest.mark.slow
def test_bench_coach_measures_a_checkpoint(checkpoint) -> None:
    from study.tools.bench import bench_coach

    out, _ = checkpoint
    report = bench_coach(str(out))
    assert str(out) in report
    for line in ("decision", "online", "batched"):
        assert any(r.startswith(line) for r in report.splitlines())


def _table3_record(gain: float, noise: float, rng) -> dict:
    """A Table 3 record of made-up runs: AST beats A by ``gain`` in weighted F1 on every pair
    of split and seed, plus noise; the other task sets equal A."""
    from study.experiment.training import TABLE3_SIZES, TABLE3_TASKS
    runs = []
    for target in ("spoken", "applicable"):
        for split in range(3):
            for _, fraction, count in TABLE3_SIZES:
                for seed in range(5):
                    base = rng.uniform(0.5, 0.7)  # a pair's own level, shared by its task sets
                    for tasks in TABLE3_TASKS:
                        f1 = base + (gain + rng.normal(0, noise) if tasks == "AST" else 0.0)
                        runs.append({"target": target, "split_seed": split, "tasks": tasks,
                                     "labelled_fraction": fraction, "labelled_count": count,
                                     "seed": seed, "labelled_windows": count or 100,
                                     "coach": {"weighted_f1": f1, "hamming_loss": 1 - f1},
                                     "weighted_random": {"weighted_f1": 0.2,
                                                         "hamming_loss": 0.5}})
    return {"runs": runs, "seeds": 5, "splits": 3, "label_targets": ["spoken", "applicable"],
            "targets": {}, "ceilings": [{"spoken": {"weighted_f1": 0.9, "hamming_loss": 0.02},
                                         "applicable": {"weighted_f1": 0.95,
                                                        "hamming_loss": 0.01}}] * 3,
            "command": "trackcoach evaluate --table3", "commit": "0" * 40, "wall_s": 60.0,
            "workers": 2, "data": ["d"], "data_digest": "x", "recipes": [],
            "stretch_commits": []}


def test_table3_pairs_each_task_set_with_a_on_the_same_split_and_seed() -> None:
    from study.experiment.training import TABLE3_SIZES, paired_gain, table3_markdown
    rng = np.random.default_rng(3)
    record = _table3_record(0.03, 0.01, rng)
    gain = paired_gain(record["runs"], "spoken", TABLE3_SIZES[0], "AST")
    # the pairs' own levels spread by 0.2; paired, the interval is the noise's, about the gain
    assert gain["pairs"] == 15 and gain["low"] < 0.03 < gain["high"]
    assert gain["high"] - gain["low"] < 0.02 and gain["low"] > 0
    assert paired_gain(record["runs"], "spoken", TABLE3_SIZES[0], "AS")["mean"] == 0.0
    md = table3_markdown(record)
    # the paper's gain is beside the spoken label's (its label), not the applicable one's
    assert md.count("the paper's AST - A") == 1
    assert "+0.020 (AST 77.8 against A 75.8, in percent)" in md
    assert "+0.036 (AST 38.1 against A 34.5, in percent)" in md
    assert "(asked: at least 0.9, not met)" in md and "(asked: at least 0.85, not met)" in md
