"""Training the coach: driver-wise splits, the multi-task losses, mixed batches and early stopping.

The data are windows (``coach.features`` layout) as arrays over windows: ``history``, ``map``,
``map_mask``, ``future``, ``skill``, ``labels``, ``labelled`` and ``driver`` (any object with
those attributes; ``coach.windows.Windows`` is one). Drivers, never windows, are split into
training, validation and test sets, so a coach is always judged on students it has not seen.

Task sets choose the heads that train: ``A`` teacher actions alone; ``AT`` with trajectory
prediction; ``AS`` with skill estimation; ``AST`` with both. The teacher loss is binary
cross-entropy weighted per class by negatives / positives over the labelled training windows; the
trajectory loss the minimum over the Q modes of the average displacement error; the skill loss the
mean squared error of the normalised skill vector; the total ``a1 L_teacher + a2 L_traj + a3
L_skill``. Only a share (or a count) of the labelled training windows keep their labels; with an
auxiliary task, every batch mixes labelled windows (all heads) with windows of the training pool
whose labels are not used (auxiliary heads only), as the paper's semi-supervised setting; the pool
is every training window, or the labelled ones and a given multiple of them more.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from torch import nn

from coach.metrics import choose_thresholds, min_ade
from coach.model import CoachNet, ModelConfig, Normaliser, predict
from coach.targets import TARGETS, target_arrays

TASKS = {"A": (True, False, False), "AT": (True, True, False), "AS": (True, False, True),
         "AST": (True, True, True)}


@dataclass(frozen=True)
class TrainConfig:
    """How a coach is trained.

    Attributes:
      tasks: task set, one of ``TASKS``.
      labelled_fraction: share of the labelled training windows that keep their labels.
      labelled_count: keep exactly this many labelled windows instead (None: use the fraction).
      seed: the seed of the labelled subset, the initial weights and the batches.
      split_seed: the seed of the driver split (fixed across training seeds, so every seed is
        judged on the same students).
      validation_share, test_share: shares of the drivers held out for early stopping and for
        evaluation.
      epochs: most passes over the training pool.
      patience: epochs without a better validation loss before stopping.
      batch_size: windows per batch.
      learning_rate: Adam's step size.
      weight_teacher, weight_trajectory, weight_skill: a1, a2, a3.
      threads: torch's CPU threads.
      auxiliary_multiple: the windows the auxiliary heads learn from besides the labelled
        ones, as a multiple of the labelled windows, drawn from the training drivers' others
        (None: all of them; 0: the labelled windows alone).
      target: the label the teacher head learns (``coach.targets.TARGETS``): ``spoken`` (the
        paper's) or ``applicable``.
      soft_targets: learn the applicable label's scores (``coach.targets``) instead of its 0
        or 1 (the thresholds and class weights stay the label's).
      model: the architecture.
    """

    tasks: str = "AST"
    labelled_fraction: float = 1.0
    labelled_count: int | None = None
    seed: int = 0
    split_seed: int = 0
    validation_share: float = 0.15
    test_share: float = 0.2
    epochs: int = 40
    patience: int = 6
    batch_size: int = 256
    learning_rate: float = 2e-3
    weight_teacher: float = 1.0
    weight_trajectory: float = 0.5
    weight_skill: float = 0.5
    threads: int = 2
    auxiliary_multiple: float | None = None
    target: str = "spoken"
    soft_targets: bool = False
    model: ModelConfig = field(default_factory=ModelConfig)

    def validate(self) -> TrainConfig:
        checks = {"tasks": self.tasks in TASKS,
                  "labelled_fraction": 0.0 < self.labelled_fraction <= 1.0,
                  "labelled_count": self.labelled_count is None or self.labelled_count >= 1,
                  "validation_share": 0.0 < self.validation_share < 0.5,
                  "test_share": 0.0 < self.test_share < 0.5,
                  "epochs": self.epochs >= 1, "patience": self.patience >= 1,
                  "batch_size": self.batch_size >= 8, "learning_rate": self.learning_rate > 0,
                  "threads": self.threads >= 1, "target": self.target in TARGETS,
                  "auxiliary_multiple": self.auxiliary_multiple is None or
                  self.auxiliary_multiple >= 0.0,
                  "soft_targets": not self.soft_targets or self.target == "applicable"}
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"training: {name} = {getattr(self, name)!r} is out of range")
        self.model.validate()
        return self


@dataclass
class Split:
    """Window indices of the training, validation and test drivers."""

    train: np.ndarray
    validation: np.ndarray
    test: np.ndarray
    test_drivers: list[str]


def split_by_driver(driver: np.ndarray, validation_share: float, test_share: float,
                    seed: int) -> Split:
    """Drivers shuffled with ``seed`` and cut into test, validation and training sets (at
    least one driver each)."""
    names = np.array(sorted(set(driver.tolist())))
    if names.size < 3:
        raise ValueError(f"training: {names.size} drivers; a driver-wise split needs three")
    order = np.random.default_rng([seed, 11]).permutation(names.size)
    n_test = max(1, int(round(test_share * names.size)))
    n_val = max(1, int(round(validation_share * names.size)))
    test, val = set(names[order[:n_test]]), set(names[order[n_test:n_test + n_val]])
    where = lambda group: np.flatnonzero(np.isin(driver, list(group)))  # noqa: E731
    train = set(names) - test - val
    return Split(where(train), where(val), where(test), sorted(test))


def pos_weights(labels: np.ndarray) -> np.ndarray:
    """Per-class weight negatives / positives (1 where a class has no positive)."""
    pos = labels.sum(axis=0)
    neg = labels.shape[0] - pos
    return np.where(pos > 0, neg / np.maximum(pos, 1), 1.0)


class Tensors:
    """A data set's normalised inputs and targets as torch tensors, indexed by window."""

    def __init__(self, data, norm: Normaliser, labels: np.ndarray) -> None:
        """``labels`` [windows, categories]: what the teacher head learns."""
        self.history = torch.from_numpy(norm.history(np.asarray(data.history)))
        self.polylines = torch.from_numpy(norm.polylines(np.asarray(data.map)))
        self.mask = torch.from_numpy(np.asarray(data.map_mask, dtype=bool))
        self.future = torch.from_numpy(norm.positions(np.asarray(data.future)))
        self.skill = torch.from_numpy(norm.skill(np.asarray(data.skill)))
        self.labels = torch.from_numpy(np.asarray(labels, dtype=np.float32))

    def batch(self, idx: np.ndarray):
        i = torch.from_numpy(np.asarray(idx, dtype=np.int64))
        return (self.history[i], self.polylines[i], self.mask[i], self.future[i],
                self.skill[i], self.labels[i])


@dataclass
class Losses:
    teacher: float = math.nan
    trajectory: float = math.nan
    skill: float = math.nan
    total: float = math.nan


class Objective:
    """The multi-task loss of a task set."""

    def __init__(self, cfg: TrainConfig, pos_weight: np.ndarray) -> None:
        self.cfg = cfg
        self.use = TASKS[cfg.tasks]
        self.bce = nn.BCEWithLogitsLoss(pos_weight=torch.tensor(pos_weight, dtype=torch.float32))

    def __call__(self, outputs, future, skill, labels, labelled: torch.Tensor):
        logits, trajectories, skill_hat = outputs
        parts = {}
        total = torch.zeros(())
        if self.use[0] and bool(labelled.any()):
            parts["teacher"] = self.bce(logits[labelled], labels[labelled])
            total = total + self.cfg.weight_teacher * parts["teacher"]
        if self.use[1]:
            parts["trajectory"] = min_ade(trajectories, future).mean()
            total = total + self.cfg.weight_trajectory * parts["trajectory"]
        if self.use[2]:
            parts["skill"] = nn.functional.mse_loss(skill_hat, skill)
            total = total + self.cfg.weight_skill * parts["skill"]
        return total, parts


@dataclass
class TrainResult:
    """A trained coach and what its training did."""

    net: CoachNet
    norm: Normaliser
    cfg: TrainConfig
    split: Split
    labelled_train: np.ndarray
    history: list[dict]
    best_epoch: int
    seconds: float
    pos_weight: np.ndarray
    thresholds: np.ndarray
    pool_windows: int = 0  # the training windows the auxiliary heads learnt from


def _labelled_subset(candidates: np.ndarray, cfg: TrainConfig) -> np.ndarray:
    rng = np.random.default_rng([cfg.seed, 13])
    keep = cfg.labelled_count if cfg.labelled_count is not None else \
        max(1, int(round(cfg.labelled_fraction * candidates.size)))
    if keep > candidates.size:
        raise ValueError(f"training: {keep} labelled windows asked for, the training drivers "
                         f"have {candidates.size}")
    return np.sort(rng.choice(candidates, size=keep, replace=False))


def _auxiliary_pool(train: np.ndarray, lab_train: np.ndarray, cfg: TrainConfig) -> np.ndarray:
    """The training windows the auxiliary heads learn from: all of the training drivers', or
    the labelled ones and ``auxiliary_multiple`` times as many of the others."""
    if cfg.auxiliary_multiple is None:
        return train
    others = np.setdiff1d(train, lab_train)
    keep = int(round(cfg.auxiliary_multiple * lab_train.size))
    if keep - others.size <= math.ceil(cfg.auxiliary_multiple):
        # a fifth labelled and four times as many more is every training window, but for the
        # rounding of the fifth
        keep = min(keep, others.size)
    if keep > others.size:
        raise ValueError(f"training: auxiliary_multiple {cfg.auxiliary_multiple:g} asks "
                         f"{keep} other windows, the training drivers have {others.size}")
    extra = np.random.default_rng([cfg.seed, 19]).choice(others, size=keep, replace=False)
    return np.sort(np.concatenate([lab_train, extra]))


def train(data, cfg: TrainConfig, progress=None) -> TrainResult:
    """Train a coach on ``data``; ``progress(epoch, record)`` after every epoch."""
    cfg.validate()
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    started = time.perf_counter()
    driver = np.asarray(data.driver)
    labels, labelled = target_arrays(data, cfg.target)
    learnt = target_arrays(data, cfg.target, cfg.soft_targets)[0]
    split = split_by_driver(driver, cfg.validation_share, cfg.test_share, cfg.split_seed)
    candidates = split.train[labelled[split.train]]
    need = ("a teaching data set, --coach oracle, is needed" if cfg.target == "spoken" else
            "a teaching data set whose logs hold the teacher's scores is needed")
    if candidates.size == 0:
        raise ValueError(f"training: no windows with the {cfg.target} label among the "
                         f"training drivers ({need})")
    lab_train = _labelled_subset(candidates, cfg)
    val_lab = split.validation[labelled[split.validation]]
    if val_lab.size == 0:
        raise ValueError(f"training: no windows with the {cfg.target} label among the "
                         "validation drivers")
    train_pool = _auxiliary_pool(split.train, lab_train, cfg)
    norm = Normaliser.fit(np.asarray(data.history)[train_pool], np.asarray(data.skill)[train_pool],
                          np.asarray(data.map)[train_pool])
    tensors = Tensors(data, norm, learnt)
    weight = pos_weights(labels[lab_train])
    objective = Objective(cfg, weight)
    net = CoachNet(cfg.model)
    optimiser = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate)
    rng = np.random.default_rng([cfg.seed, 17])
    auxiliary = any(TASKS[cfg.tasks][1:])
    n_lab_batch = min(lab_train.size, cfg.batch_size // 2 if auxiliary else cfg.batch_size)
    steps = max(1, math.ceil((train_pool.size if auxiliary else lab_train.size) / cfg.batch_size))
    best, best_epoch, best_state, stale = math.inf, 0, None, 0
    record: list[dict] = []
    lab_order, lab_at = rng.permutation(lab_train), 0
    for epoch in range(cfg.epochs):
        net.train()
        pool_order = rng.permutation(train_pool)
        sums: dict[str, float] = {}
        for step in range(steps):
            # the next labelled windows of a cycling shuffle (a new order once it is used up)
            parts, need = [], n_lab_batch
            while need:
                if lab_at >= lab_order.size:
                    lab_order, lab_at = rng.permutation(lab_train), 0
                k = min(need, lab_order.size - lab_at)
                parts.append(lab_order[lab_at:lab_at + k])
                lab_at, need = lab_at + k, need - k
            idx_lab = np.concatenate(parts).astype(int)
            if auxiliary:
                n_rest = cfg.batch_size - idx_lab.size
                idx_rest = pool_order[step * n_rest:(step + 1) * n_rest]
                idx = np.concatenate([idx_lab, idx_rest])
            else:
                idx = idx_lab
            mask = torch.zeros(idx.size, dtype=torch.bool)
            mask[:idx_lab.size] = True
            h, p, m, fut, sk, lab = tensors.batch(idx)
            loss, parts = objective(net(h, p, m), fut, sk, lab, mask)
            optimiser.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(net.parameters(), 5.0)
            optimiser.step()
            for k, v in parts.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach())
        val = evaluate_losses(net, tensors, objective, val_lab, split.validation)
        entry = {"epoch": epoch, **{f"train_{k}": v / steps for k, v in sums.items()},
                 **{f"val_{k}": v for k, v in asdict(val).items() if not math.isnan(v)}}
        record.append(entry)
        if progress is not None:
            progress(epoch, entry)
        if val.total < best - 1e-4:
            best, best_epoch, stale = val.total, epoch, 0
            best_state = copy.deepcopy(net.state_dict())
        else:
            stale += 1
            if stale >= cfg.patience:
                break
    net.load_state_dict(best_state)
    net.eval()
    # the decision thresholds are the validation drivers' (never the test drivers'), on the
    # calibrated probabilities
    probs, _, _ = predict(net, norm, np.asarray(data.history)[val_lab],
                          np.asarray(data.map)[val_lab], np.asarray(data.map_mask)[val_lab],
                          weight)
    thresholds = choose_thresholds(probs, labels[val_lab])
    return TrainResult(net, norm, cfg, split, lab_train, record, best_epoch,
                       time.perf_counter() - started, weight, thresholds,
                       int(train_pool.size) if auxiliary else 0)


@torch.no_grad()
def evaluate_losses(net: CoachNet, tensors: Tensors, objective: Objective,
                    labelled_idx: np.ndarray, all_idx: np.ndarray, batch: int = 2048) -> Losses:
    """The validation losses: teacher over the labelled windows, the auxiliary ones over all;
    ``total`` weighs them as training does (the early-stopping criterion)."""
    net.eval()
    cfg, use = objective.cfg, objective.use
    out = Losses()
    total = 0.0
    if use[0]:
        vals = []
        for k in range(0, labelled_idx.size, batch):
            h, p, m, fut, sk, lab = tensors.batch(labelled_idx[k:k + batch])
            logits, _, _ = net(h, p, m)
            vals.append(float(objective.bce(logits, lab)) * h.shape[0])
        out.teacher = sum(vals) / labelled_idx.size
        total += cfg.weight_teacher * out.teacher
    if use[1] or use[2]:
        ade, mse = 0.0, 0.0
        for k in range(0, all_idx.size, batch):
            h, p, m, fut, sk, lab = tensors.batch(all_idx[k:k + batch])
            _, traj, skill = net(h, p, m)
            ade += float(min_ade(traj, fut).sum())
            mse += float(((skill - sk) ** 2).mean(dim=1).sum())
        if use[1]:
            out.trajectory = ade / all_idx.size
            total += cfg.weight_trajectory * out.trajectory
        if use[2]:
            out.skill = mse / all_idx.size
            total += cfg.weight_skill * out.skill
    out.total = total
    return out
