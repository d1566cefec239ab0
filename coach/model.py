"""The coach's multi-task imitation-learning network: teacher actions, future trajectories and skill from history and map.

The paper's architecture (after VectorNet and MultiPath), on dense tensors with masks:

- a trajectory encoder over the 4 s history: a per-step MLP (of two 10 Hz samples at a time),
  then an LSTM (the paper's choice for track data) or a transformer encoder;
- a map encoder over the polylines (left edge, centre line, right edge, racing line): a per-point
  MLP of each point (position and the racing line's speed there), its segment to the next point
  and its polyline's kind, max-pooled per
  polyline, then self-attention across the polylines;
- cross-attention of every history step to the polylines;
- anchor layers: Q learned anchors attend over the fused sequence, each one mode of the future
  (MultiPath's anchors); the sequence is also max-pooled over time and the anchors over their own
  dimension, and the two pooled codes feed the heads;
- three heads: teacher actions (multi-label logits over ``coach.instructions.CATEGORIES``), Q
  future trajectories (per-step displacements summed into positions, one per anchor), and the
  skill vector.

Inputs and targets are normalised by the ``Normaliser`` fitted on the training set and stored with
the weights; the network never sees metres or radians directly.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from coach.features import (FUTURE_STEPS, HISTORY_FEATURES, HISTORY_STEPS, MAP_FEATURES,
                            POLYLINES, SKILL_FEATURES)
from coach.instructions import CATEGORIES


TIME_GROUP = 2  # history samples per step of the encoded sequence
assert HISTORY_STEPS % TIME_GROUP == 0


@dataclass(frozen=True)
class ModelConfig:
    """The network's architecture.

    Attributes:
      encoder: the trajectory encoder after its MLP, ``lstm`` or ``transformer``.
      hidden: width of every layer.
      heads: attention heads.
      anchors: learned anchors, one future mode each (Q).
      transformer_layers: layers of the transformer encoder (when chosen).
      dropout: dropout in the heads.
    """

    encoder: str = "lstm"
    hidden: int = 64
    heads: int = 4
    anchors: int = 6
    transformer_layers: int = 2
    dropout: float = 0.1

    def validate(self) -> ModelConfig:
        if self.encoder not in ("lstm", "transformer"):
            raise ValueError(f"model: encoder {self.encoder!r} is not lstm or transformer")
        if self.hidden % self.heads:
            raise ValueError(f"model: hidden {self.hidden} is not a multiple of heads "
                             f"{self.heads}")
        if not 1 <= self.anchors <= 64:
            raise ValueError(f"model: anchors {self.anchors} out of range 1 to 64")
        return self

    def to_dict(self) -> dict:
        return asdict(self)


def _mlp(n_in: int, hidden: int, n_out: int, dropout: float = 0.0) -> nn.Sequential:
    layers: list[nn.Module] = [nn.Linear(n_in, hidden), nn.ReLU()]
    if dropout:
        layers.append(nn.Dropout(dropout))
    layers.append(nn.Linear(hidden, n_out))
    return nn.Sequential(*layers)


class CoachNet(nn.Module):
    """The network. ``forward(history, polylines, mask)`` on normalised inputs returns teacher
    logits [B, 5], trajectories [B, Q, F, 2] (normalised positions) and skill [B, 9]
    (``SKILL_FEATURES``)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg.validate()
        d = cfg.hidden
        n_hist = len(HISTORY_FEATURES)
        n_poly = len(POLYLINES)
        # the per-step MLP reads the history two 10 Hz samples at a time (a 5 Hz sequence: half
        # the recurrent and attention work, no sample dropped)
        self.step_mlp = _mlp(TIME_GROUP * n_hist, d, d)
        if cfg.encoder == "lstm":
            self.sequence = nn.LSTM(d, d, batch_first=True)
        else:
            self.position = nn.Parameter(torch.zeros(1, 64, d))
            layer = nn.TransformerEncoderLayer(d, cfg.heads, 2 * d, dropout=0.0,
                                               batch_first=True)
            self.sequence = nn.TransformerEncoder(layer, cfg.transformer_layers,
                                                  enable_nested_tensor=False)
        # a point: its features and the segment to the next point, then its polyline's kind
        # (a learned offset per kind: the first layer of a one-hot input, without the one-hots)
        # (a point is five numbers: half the width suffices inside its MLP, and the map is the
        # largest tensor the network handles)
        self.point_in = nn.Linear(len(MAP_FEATURES) + 2, d // 2)
        self.kind_embedding = nn.Parameter(torch.zeros(n_poly, d // 2))
        self.point_out = nn.Linear(d // 2, d)
        self.polyline_attention = nn.MultiheadAttention(d, cfg.heads, batch_first=True)
        self.polyline_norm = nn.LayerNorm(d)
        self.cross_attention = nn.MultiheadAttention(d, cfg.heads, batch_first=True)
        self.cross_norm = nn.LayerNorm(d)
        self.anchors = nn.Parameter(0.1 * torch.randn(cfg.anchors, d))
        self.anchor_attention = nn.MultiheadAttention(d, cfg.heads, batch_first=True)
        self.anchor_norm = nn.LayerNorm(d)
        self.teacher_head = _mlp(2 * d, d, len(CATEGORIES), cfg.dropout)
        # the trajectory head is an MLP of (pooled code, mode code); its first layer is split in
        # two so the pooled code is not copied once per mode
        self.trajectory_pooled = nn.Linear(d, d)
        self.trajectory_mode = nn.Linear(d, d, bias=False)
        self.trajectory_out = nn.Linear(d, FUTURE_STEPS * 2)
        self.skill_head = _mlp(2 * d, d, len(SKILL_FEATURES), cfg.dropout)

    def encode_map(self, polylines: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor,
                                                                              torch.Tensor]:
        """Polyline codes [B, L, d] and which polylines have any point [B, L]."""
        # the segment to the next point, where that point exists (the last point's is zero)
        xy = polylines[..., :2]
        segment = torch.diff(xy, dim=2, append=xy[:, :, -1:])
        segment = segment * torch.cat([mask[:, :, 1:], torch.zeros_like(mask[:, :, :1])],
                                      dim=2)[..., None]
        first = self.point_in(torch.cat([polylines, segment], dim=-1))
        points = self.point_out(torch.relu(first + self.kind_embedding[None, :, None, :]))
        if not bool(mask.all()):
            points = points.masked_fill(~mask[..., None], -1e9)
        codes = points.amax(dim=2)
        present = mask.any(dim=2)
        codes = codes.masked_fill(~present[..., None], 0.0)
        attended, _ = self.polyline_attention(codes, codes, codes, key_padding_mask=~present)
        return self.polyline_norm(codes + attended), present

    def forward(self, history: torch.Tensor, polylines: torch.Tensor, mask: torch.Tensor):
        b, n_t, n_f = history.shape
        steps = self.step_mlp(history.reshape(b, n_t // TIME_GROUP, TIME_GROUP * n_f))
        if self.cfg.encoder == "lstm":
            sequence, _ = self.sequence(steps)
        else:
            sequence = self.sequence(steps + self.position[:, :steps.shape[1]])
        codes, present = self.encode_map(polylines, mask)
        fused, _ = self.cross_attention(sequence, codes, codes, key_padding_mask=~present)
        fused = self.cross_norm(sequence + fused)
        queries = self.anchors[None].expand(fused.shape[0], -1, -1)
        modes, _ = self.anchor_attention(queries, fused, fused)
        modes = self.anchor_norm(queries + modes)  # [B, Q, d]
        over_time = fused.amax(dim=1)  # [B, d]
        pooled = torch.cat([over_time, modes.amax(dim=1)], dim=-1)
        teacher = self.teacher_head(pooled)
        skill = self.skill_head(pooled)
        hidden = torch.relu(self.trajectory_pooled(over_time)[:, None] +
                            self.trajectory_mode(modes))
        steps_out = self.trajectory_out(hidden).view(*modes.shape[:2], FUTURE_STEPS, 2)
        trajectories = torch.cumsum(steps_out, dim=2)
        return teacher, trajectories, skill


@dataclass
class Normaliser:
    """Feature scales fitted on a training set: per-feature mean and spread of the history and
    skill, one length scale for map and trajectory positions (so the car's frame keeps its
    geometry), and the mean and spread of the map's line speed."""

    history_mean: np.ndarray
    history_std: np.ndarray
    skill_mean: np.ndarray
    skill_std: np.ndarray
    position_scale_m: float
    line_speed_mean_mps: float
    line_speed_std_mps: float

    @staticmethod
    def fit(history: np.ndarray, skill: np.ndarray, polylines: np.ndarray) -> Normaliser:
        flat = history.reshape(-1, history.shape[-1])
        speed = polylines[..., 2]
        return Normaliser(flat.mean(axis=0), np.maximum(flat.std(axis=0), 1e-3),
                          skill.mean(axis=0), np.maximum(skill.std(axis=0), 1e-3),
                          float(max(np.abs(polylines[..., :2]).mean(), 1.0)),
                          float(speed.mean()), float(max(speed.std(), 1e-3)))

    def history(self, h: np.ndarray) -> np.ndarray:
        return ((h - self.history_mean) / self.history_std).astype(np.float32)

    def polylines(self, p: np.ndarray) -> np.ndarray:
        out = np.empty(p.shape, dtype=np.float32)
        out[..., :2] = self.positions(p[..., :2])
        out[..., 2] = (p[..., 2] - self.line_speed_mean_mps) / self.line_speed_std_mps
        return out

    def positions(self, xy: np.ndarray) -> np.ndarray:
        """Positions (future trajectories) in the map's length scale."""
        return (xy / self.position_scale_m).astype(np.float32)

    def skill(self, s: np.ndarray) -> np.ndarray:
        return ((s - self.skill_mean) / self.skill_std).astype(np.float32)

    def skill_back(self, s: np.ndarray) -> np.ndarray:
        return s * self.skill_std + self.skill_mean

    def to_dict(self) -> dict:
        return {"history_mean": self.history_mean.tolist(),
                "history_std": self.history_std.tolist(),
                "skill_mean": self.skill_mean.tolist(), "skill_std": self.skill_std.tolist(),
                "position_scale_m": self.position_scale_m,
                "line_speed_mean_mps": self.line_speed_mean_mps,
                "line_speed_std_mps": self.line_speed_std_mps}

    @staticmethod
    def from_dict(d: dict) -> Normaliser:
        return Normaliser(np.array(d["history_mean"]), np.array(d["history_std"]),
                          np.array(d["skill_mean"]), np.array(d["skill_std"]),
                          float(d["position_scale_m"]), float(d["line_speed_mean_mps"]),
                          float(d["line_speed_std_mps"]))


def calibrated(logits: torch.Tensor, class_weights) -> torch.Tensor:
    """Instruction probabilities from the teacher head's logits, trained with binary
    cross-entropy whose positives weigh ``class_weights`` [5] each (``coach.train.pos_weights``).
    That loss is least where sigmoid(logit) = w p / (w p + 1 - p), i.e. at logit(p) + log(w): a
    raw output overstates each class by its weight (about 40 for brake, 1.5 for accelerate), so
    a rare class wins an argmax. Taking log(w) away gives back p, the probability the ranking
    and the thresholds mean."""
    shift = torch.log(torch.as_tensor(np.asarray(class_weights, dtype=np.float32)))
    return torch.sigmoid(logits - shift.to(logits.dtype))


def odds(probabilities: np.ndarray) -> np.ndarray:
    """p / (1 - p), finite for a probability that rounds to 1."""
    p = np.asarray(probabilities, dtype=float)
    return p / np.maximum(1.0 - p, 1e-12)


@torch.no_grad()
def predict(net: CoachNet, norm: Normaliser, history: np.ndarray, polylines: np.ndarray,
            mask: np.ndarray, class_weights, batch: int = 4096
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Calibrated instruction probabilities [N, 5] (``calibrated``, with the class weights the
    network was trained with), trajectories [N, Q, F, 2] (m) and skill [N, 9] of windows, in
    batches."""
    net.eval()
    probs, trajs, skills = [], [], []
    for k in range(0, history.shape[0], batch):
        h = torch.from_numpy(norm.history(history[k:k + batch]))
        p = torch.from_numpy(norm.polylines(polylines[k:k + batch]))
        m = torch.from_numpy(np.asarray(mask[k:k + batch], dtype=bool))
        logits, traj, skill = net(h, p, m)
        probs.append(calibrated(logits, class_weights).numpy())
        trajs.append(traj.numpy() * norm.position_scale_m)
        skills.append(norm.skill_back(skill.numpy()))
    return np.concatenate(probs), np.concatenate(trajs), np.concatenate(skills)
