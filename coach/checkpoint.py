"""Coach checkpoints: the weights as safetensors and a JSON config, written atomically, checked on load against this software.

A checkpoint folder holds ``model.safetensors`` and ``config.json`` (the architecture, the
vocabulary, the window layout, the normaliser, the class weights its teacher head was trained with,
the decision thresholds, the label it learnt with its horizon (``coach.targets``) and what the
coach was trained on). The config is written last: a folder without it is not a checkpoint.
Loading refuses another format, vocabulary, layout or architecture, a checkpoint without its
class weights (whose outputs cannot be read as probabilities, ``coach.model.calibrated``) and one
that does not name its label, with a ``CheckpointError`` naming the file and the field.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from coach.features import layout, layout_difference
from coach.instructions import CATEGORIES
from coach.model import CoachNet, ModelConfig, Normaliser
from coach.speaking import SpeakingSettings
from coach.targets import APPLICABLE_S, TARGETS, target_records
from tracks.files import atomic_output, atomic_write_text, read_json

if TYPE_CHECKING:
    from coach.train import TrainResult

# 2: the class weights of the teacher head's loss are stored, and the thresholds are on the
# calibrated probabilities; 3: the label it learnt (``coach.targets``) is named, with its horizon
CHECKPOINT_FORMAT = 3
WEIGHTS = "model.safetensors"
CONFIG = "config.json"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used (missing, another architecture, vocabulary or feature
    layout); ``str()`` names the file and the mismatch."""


def save_checkpoint(result: TrainResult, directory: str | Path, data_digest: str,
                    metrics: dict | None = None, speaking: dict | None = None,
                    targets: dict | None = None) -> Path:
    """The weights (safetensors) and a JSON config, each written whole, the config last (a
    checkpoint without its config is not one); ``speaking`` the rule it speaks by in the loop
    (``coach.speaking.SpeakingSettings`` fields and per-category ``offsets``, as fitted by
    ``coach.replay.fit_offsets``; None: the oracle's rule, no offsets); ``targets`` the data
    sets' targets table (``coach.datasets.dataset_targets``; None: the default horizons), whose
    entry for the label it learnt it keeps as ``target``."""
    from safetensors.torch import save_file

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    targets = targets or target_records(APPLICABLE_S)
    config = {
        "format": CHECKPOINT_FORMAT, "architecture": result.cfg.model.to_dict(),
        "target": {"name": result.cfg.target, "soft": result.cfg.soft_targets,
                   **targets[result.cfg.target]},
        "vocabulary": list(CATEGORIES), "layout": layout(),
        "normaliser": result.norm.to_dict(),
        "class_weights": dict(zip(CATEGORIES, (float(w) for w in result.pos_weight))),
        "thresholds": dict(zip(CATEGORIES, (float(t) for t in result.thresholds))),
        "training": {**{k: v for k, v in asdict(result.cfg).items() if k != "model"},
                     "best_epoch": result.best_epoch, "seconds": round(result.seconds, 1),
                     "labelled_windows": int(result.labelled_train.size),
                     "test_drivers": result.split.test_drivers},
        "data_digest": data_digest, "metrics": metrics or {},
    }
    if speaking is not None:
        config["speaking"] = speaking
    with atomic_output(directory / WEIGHTS) as tmp:
        save_file({k: v.contiguous() for k, v in result.net.state_dict().items()}, str(tmp))
    atomic_write_text(directory / CONFIG, json.dumps(config, indent=1) + "\n")
    return directory


@dataclass
class Checkpoint:
    """A loaded coach: the network in eval mode, its normaliser, its decision thresholds (one
    per category, or one for all) on calibrated probabilities, the class weights of its
    training loss (``coach.model.calibrated`` reads its outputs with them) and config."""

    net: CoachNet
    norm: Normaliser
    threshold: np.ndarray | float
    config: dict
    class_weights: np.ndarray
    # the rule it speaks by in the loop: its settings and per-category offsets (None: the
    # oracle's rule, no offsets)
    speaking: SpeakingSettings | None = None
    offsets: np.ndarray | None = None


def load_checkpoint(directory: str | Path) -> Checkpoint:
    """A checkpoint folder; another format, vocabulary, feature layout or architecture is a
    ``CheckpointError`` naming the file and what differs."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    directory = Path(directory)
    config_path, weights_path = directory / CONFIG, directory / WEIGHTS
    config = read_json(config_path, CheckpointError, "no such file (not a coach checkpoint)")
    if not isinstance(config, dict):
        raise CheckpointError(f"{config_path}: not a checkpoint config")
    if config.get("format") == 1 and "class_weights" not in config:
        raise CheckpointError(f"{config_path}: class_weights: missing (format 1, written before "
                              "checkpoints kept the class weights that calibrate their outputs; "
                              "train it again)")
    if config.get("format") == 2 and "target" not in config:
        raise CheckpointError(f"{config_path}: target: missing (format 2, written before "
                              "checkpoints named the label they learnt; train it again)")
    if config.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{config_path}: format {config.get('format')!r}, this software "
                              f"reads {CHECKPOINT_FORMAT}")
    if config.get("vocabulary") != list(CATEGORIES):
        raise CheckpointError(f"{config_path}: vocabulary {config.get('vocabulary')} differs "
                              f"from this software's {list(CATEGORIES)}")
    differs = layout_difference(config.get("layout") or {})
    if differs:
        raise CheckpointError(f"{config_path}: layout.{differs}")
    try:
        model_cfg = ModelConfig(**config.get("architecture", {})).validate()
    except TypeError as exc:
        raise CheckpointError(f"{config_path}: architecture: {exc}") from None
    except ValueError as exc:
        raise CheckpointError(f"{config_path}: architecture: {exc}") from None
    try:
        state = load_file(str(weights_path))
    except FileNotFoundError:
        raise CheckpointError(f"{weights_path}: no such file") from None
    except (SafetensorError, OSError) as exc:
        raise CheckpointError(f"{weights_path}: unreadable ({exc})") from None
    net = CoachNet(model_cfg)
    expected = net.state_dict()
    for name, tensor in expected.items():
        if name not in state:
            raise CheckpointError(f"{weights_path}: no tensor {name} (another architecture)")
        if tuple(state[name].shape) != tuple(tensor.shape):
            raise CheckpointError(f"{weights_path}: {name} has shape {tuple(state[name].shape)},"
                                  f" the architecture needs {tuple(tensor.shape)}")
    extra = sorted(set(state) - set(expected))
    if extra:
        raise CheckpointError(f"{weights_path}: unexpected tensor {extra[0]} (another "
                              "architecture)")
    net.load_state_dict(state)
    net.eval()
    try:
        norm = Normaliser.from_dict(config["normaliser"])
    except (KeyError, TypeError) as exc:
        raise CheckpointError(f"{config_path}: normaliser: missing {exc}") from None
    weights = config.get("class_weights")
    if weights is None:
        raise CheckpointError(f"{config_path}: class_weights: missing (the outputs cannot be "
                              "read as probabilities without them)")
    if not isinstance(weights, dict) or list(weights) != list(CATEGORIES) or not all(
            isinstance(v, (int, float)) and np.isfinite(v) and v > 0.0 for v in weights.values()):
        raise CheckpointError(f"{config_path}: class_weights {weights!r} are not one positive "
                              f"number per category of {list(CATEGORIES)}")
    held = config.get("thresholds")
    if not isinstance(held, dict) or list(held) != list(CATEGORIES) or not all(
            isinstance(v, (int, float)) and 0.0 < v < 1.0 for v in held.values()):
        raise CheckpointError(f"{config_path}: thresholds {held!r} are not one per category of "
                              f"{list(CATEGORIES)} in (0, 1)")
    target = config.get("target")
    if not isinstance(target, dict) or target.get("name") not in TARGETS or not isinstance(
            target.get("horizon_s"), (int, float)):
        raise CheckpointError(f"{config_path}: target {target!r} is not a label of "
                              f"{list(TARGETS)} with its horizon_s")
    speaking, offsets = _speaking(config_path, config.get("speaking"))
    return Checkpoint(net, norm, np.array([float(v) for v in held.values()]), config,
                      np.array([float(v) for v in weights.values()]), speaking, offsets)


def _speaking(config_path: Path, held) -> tuple[SpeakingSettings | None, np.ndarray | None]:
    """The speaking rule of a config (None, None where it has none)."""
    if held is None:
        return None, None
    if not isinstance(held, dict):
        raise CheckpointError(f"{config_path}: speaking {held!r} is not a table")
    offsets = held.get("offsets")
    if not isinstance(offsets, dict) or list(offsets) != list(CATEGORIES) or not all(
            isinstance(v, (int, float)) and np.isfinite(v) for v in offsets.values()):
        raise CheckpointError(f"{config_path}: speaking.offsets {offsets!r} are not one number "
                              f"per category of {list(CATEGORIES)}")
    names = [f.name for f in fields(SpeakingSettings)]
    try:
        settings = SpeakingSettings(**{k: float(held[k]) for k in names if k in held})
        settings.validate()
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{config_path}: speaking: {exc}") from None
    return settings, np.array([float(v) for v in offsets.values()])
