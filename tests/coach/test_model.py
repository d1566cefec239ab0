"""The coach's network, losses, driver-wise split, metrics (against scikit-learn), training,
checkpoints and the online decision rule."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
from sklearn.metrics import f1_score, hamming_loss

from coach.metrics import calibration_errors, choose_thresholds, score, weighted_random
from coach.features import (FUTURE_STEPS, HISTORY_FEATURES, HISTORY_STEPS, MAP_FEATURES,
                            MAP_POINTS)
from coach.instructions import CATEGORIES
from coach.model import CoachNet, ModelConfig, Normaliser, calibrated
from coach.online import Coach, coach_rule
from coach.oracle import OracleSettings
from coach.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from coach.metrics import min_ade
from coach.train import TrainConfig, pos_weights, split_by_driver, train
from coach.windows import Windows


def _synthetic(n: int = 1200, drivers: int = 12, seed: int = 0) -> Windows:
    """Windows whose labels follow from the inputs: brake when the brake pedal was pressed at
    t0, stay_left when the racing line lies left of the car, accelerate otherwise half the
    time; the future goes on at the last speed, the skill is the mean speed."""
    rng = np.random.default_rng(seed)
    history = rng.standard_normal((n, HISTORY_STEPS, len(HISTORY_FEATURES))).astype(np.float64)
    history[:, :, 9] = (rng.uniform(size=(n, 1)) < 0.3) * rng.uniform(0.2, 1.0, (n, 1))
    polylines = rng.standard_normal((n, 4, MAP_POINTS, 3)) * 5.0
    polylines[..., 2] = 30.0 + 10.0 * rng.standard_normal((n, 1, MAP_POINTS))
    side = rng.choice([-1.0, 1.0], size=n)
    polylines[:, 3, :, 1] = side[:, None] * 3.0 + 0.1 * rng.standard_normal((n, MAP_POINTS))
    # a car's speed is smooth: one per window; its offset from the racing line the opposite
    # of the line's from the car, its speed over the line's nil
    history[:, :, 4] = history[:, -1:, 4]
    history[:, :, 10] = -polylines[:, 3, :1, 1]
    history[:, :, 11] = 0.0
    labels = np.zeros((n, len(CATEGORIES)))
    labels[:, 0] = history[:, -1, 9] > 0.1
    labels[:, 2] = side > 0
    labels[:, 1] = (labels[:, 0] == 0) & (rng.uniform(size=n) < 0.5)
    speed = 20.0 + 5.0 * history[:, -1, 4:5]
    t = np.arange(1, FUTURE_STEPS + 1) * 0.1
    future = np.stack([speed * t, np.zeros((n, FUTURE_STEPS))], axis=-1)
    # the habitual errors: accelerate's from the speed, stay_left's from the side
    skill = np.stack([history[:, :, 4].mean(axis=1), np.abs(side), history[:, :, 7].std(axis=1),
                      np.zeros(n), np.zeros(n), np.maximum(-history[:, :, 4].mean(axis=1), 0.0),
                      np.where(side > 0, 0.6, 0.1), np.zeros(n), np.zeros(n)], axis=1)
    driver = np.array([f"d{i % drivers:02d}" for i in range(n)], dtype="U64")
    # the teacher's scores: accelerate scored by the speed over the line, stay_left by the side
    scores = np.zeros((n, len(CATEGORIES)))
    scores[:, 1] = np.maximum(-history[:, -1, 4], 0.0)
    scores[:, 2] = np.where(side > 0, 0.8, 0.2)
    return Windows(history=history, map=polylines, map_mask=np.ones((n, 4, MAP_POINTS), bool),
                   future=future, skill=skill, labels=labels, labelled=np.ones(n, bool),
                   t0_s=np.arange(n, dtype=float), lap=np.zeros(n, int), driver=driver,
                   applicable=(scores >= 0.5).astype(float), scores=scores,
                   scored=np.ones(n, bool))


def test_the_network_gives_every_head_its_shape_for_both_encoders() -> None:
    for encoder in ("lstm", "transformer"):
        net = CoachNet(ModelConfig(encoder=encoder, anchors=5))
        logits, traj, skill = net(torch.randn(3, HISTORY_STEPS, len(HISTORY_FEATURES)),
                                  torch.randn(3, 4, MAP_POINTS, len(MAP_FEATURES)),
                                  torch.ones(3, 4, MAP_POINTS, dtype=torch.bool))
        assert logits.shape == (3, len(CATEGORIES)) and skill.shape == (3, 9)
        assert traj.shape == (3, 5, FUTURE_STEPS, 2)
    with pytest.raises(ValueError, match="encoder"):
        ModelConfig(encoder="gru").validate()


def test_masked_points_and_polylines_do_not_change_the_output() -> None:
    torch.manual_seed(0)
    net = CoachNet(ModelConfig()).eval()
    h, p = torch.randn(2, HISTORY_STEPS, len(HISTORY_FEATURES)), torch.randn(2, 4, MAP_POINTS, len(MAP_FEATURES))
    mask = torch.ones(2, 4, MAP_POINTS, dtype=torch.bool)
    mask[:, :, 20:] = False
    mask[:, 1] = False  # a whole polyline absent
    changed = p.clone()
    changed[:, :, 20:] = 99.0
    changed[:, 1] = -50.0
    with torch.no_grad():
        a, b = net(h, p, mask), net(h, changed, mask)
    for x, y in zip(a, b):
        torch.testing.assert_close(x, y)


def test_min_ade_takes_the_best_mode_and_pos_weights_count_negatives() -> None:
    future = torch.zeros(1, FUTURE_STEPS, 2)
    modes = torch.zeros(1, 3, FUTURE_STEPS, 2)
    modes[0, 0, :, 0] = 3.0
    modes[0, 1, :, 1] = 1.0
    modes[0, 2, :, 0] = -2.0
    assert float(min_ade(modes, future)) == pytest.approx(1.0)
    labels = np.array([[1, 0, 0, 0, 0], [1, 1, 0, 0, 0], [0, 0, 0, 0, 0], [0, 0, 0, 0, 0]])
    np.testing.assert_allclose(pos_weights(labels), [1.0, 3.0, 1.0, 1.0, 1.0])


def test_drivers_never_straddle_the_split() -> None:
    d = np.array([f"s{i % 10}" for i in range(500)])
    split = split_by_driver(d, 0.15, 0.2, seed=3)
    sets = [set(d[i]) for i in (split.train, split.validation, split.test)]
    assert all(not (a & b) for k, a in enumerate(sets) for b in sets[k + 1:])
    assert sum(len(s) for s in sets) == 10 and sets[2] == set(split.test_drivers)
    assert split.train.size + split.validation.size + split.test.size == 500
    with pytest.raises(ValueError, match="three"):
        split_by_driver(np.array(["a", "b"] * 5), 0.15, 0.2, seed=0)


def test_metrics_agree_with_scikit_learn() -> None:
    rng = np.random.default_rng(1)
    labels = (rng.uniform(size=(400, 5)) < [0.4, 0.2, 0.1, 0.3, 0.05]).astype(int)
    predicted = np.where(rng.uniform(size=labels.shape) < 0.7, labels, 1 - labels)
    s = score(predicted, labels)
    assert s.hamming_loss == pytest.approx(hamming_loss(labels, predicted), abs=1e-6)
    assert s.weighted_f1 == pytest.approx(f1_score(labels, predicted, average="weighted",
                                                   zero_division=0), abs=1e-6)
    np.testing.assert_allclose(s.per_class_f1, f1_score(labels, predicted, average=None,
                                                        zero_division=0), atol=1e-6)
    base = weighted_random(np.array([0.5, 0.1, 0.0, 1.0, 0.2]), 20_000, seed=0)
    np.testing.assert_allclose(base.mean(axis=0), [0.5, 0.1, 0.0, 1.0, 0.2], atol=0.02)


@pytest.fixture(scope="module")
def trained():
    data = _synthetic()
    cfg = TrainConfig(tasks="A", epochs=16, patience=6, batch_size=64, threads=1,
                      model=ModelConfig(hidden=32, anchors=3))
    return data, cfg, train(data, cfg)


def test_training_learns_labels_that_follow_from_the_inputs(trained) -> None:
    from coach.evaluate import evaluate

    data, cfg, result = trained
    prevalence = data.labels[result.labelled_train].mean(axis=0)
    ev = evaluate(result.net, result.norm, 0.5, result.pos_weight, data, result.split.test,
                  prevalence)
    assert set(ev.drivers) == set(result.split.test_drivers)
    # brake from the pedal in the history, stay_left from where the map's racing line lies
    assert ev.coach.per_class_f1[0] > 0.9 and ev.coach.per_class_f1[2] > 0.9
    assert ev.coach.weighted_f1 > ev.baseline.weighted_f1 + 0.25
    assert result.history[result.best_epoch]["val_total"] == min(
        r["val_total"] for r in result.history)


def test_either_target_trains_and_soft_targets_learn_the_applicable_label() -> None:
    """Trained on the applicable label (hard or its scores as soft targets), the coach is
    judged on it: accelerate from the speed in the history, stay_left from the map's side."""
    from coach.evaluate import evaluate
    from coach.targets import target_arrays

    data = _synthetic()
    for soft in (False, True):
        cfg = TrainConfig(tasks="A", epochs=16, patience=6, batch_size=64, threads=1,
                          target="applicable", soft_targets=soft,
                          model=ModelConfig(hidden=32, anchors=3))
        result = train(data, cfg)
        labels, _ = target_arrays(data, "applicable")
        np.testing.assert_allclose(result.pos_weight, pos_weights(labels[result.labelled_train]))
        ev = evaluate(result.net, result.norm, result.thresholds, result.pos_weight, data,
                      result.split.test, labels[result.labelled_train].mean(axis=0),
                      target="applicable")
        assert ev.coach.per_class_f1[1] > 0.85 and ev.coach.per_class_f1[2] > 0.9, soft
    with pytest.raises(ValueError, match="soft_targets"):
        TrainConfig(target="spoken", soft_targets=True).validate()
    with pytest.raises(ValueError, match="target"):
        TrainConfig(target="heard").validate()
    unscored = dataclasses.replace(data, scored=np.zeros(data.count, bool))
    with pytest.raises(ValueError, match="applicable label among the training drivers"):
        train(unscored, TrainConfig(tasks="A", target="applicable", epochs=1))


def test_the_auxiliary_heads_learn_the_future_and_the_skill() -> None:
    from coach.evaluate import evaluate

    data = _synthetic(800, drivers=8)
    cfg = TrainConfig(tasks="AST", epochs=8, patience=8, batch_size=64, threads=1,
                      model=ModelConfig(hidden=32, anchors=3))
    result = train(data, cfg)
    first, last = result.history[0], result.history[-1]
    assert last["val_trajectory"] < 0.5 * first["val_trajectory"]
    assert last["val_skill"] < first["val_skill"]
    ev = evaluate(result.net, result.norm, 0.5, result.pos_weight, data, result.split.test,
                  data.labels.mean(axis=0))
    travelled = np.linalg.norm(data.future[:, -1], axis=1).mean()
    assert ev.min_ade_m < 0.15 * travelled


def test_a_labelled_count_keeps_that_many_labels_and_task_a_ignores_the_rest() -> None:
    data = _synthetic(400, drivers=8)
    cfg = TrainConfig(tasks="A", labelled_count=20, epochs=2, batch_size=64, threads=1,
                      model=ModelConfig(hidden=16, anchors=2))
    result = train(data, cfg)
    assert result.labelled_train.size == 20
    assert set(data.driver[result.labelled_train]) <= set(data.driver[result.split.train])
    assert all("train_trajectory" not in r and "train_skill" not in r for r in result.history)
    with pytest.raises(ValueError, match="labelled windows"):
        train(data, dataclasses.replace(cfg, labelled_count=100_000))


def test_a_checkpoint_round_trips_and_a_mismatch_is_named(trained, tmp_path) -> None:
    data, cfg, result = trained
    path = save_checkpoint(result, tmp_path / "ckpt", "digest")
    ckpt = load_checkpoint(path)
    h, p = data.history[:8], data.map[:8]
    a = Coach(ckpt).probabilities(h, p)
    norm = result.norm
    with torch.no_grad():
        logits = result.net(torch.from_numpy(norm.history(h)), torch.from_numpy(norm.polylines(p)),
                            torch.ones(8, 4, MAP_POINTS, dtype=torch.bool))[0].numpy()
    # the outputs less the log of the class weights the loss gave the positives
    b = 1.0 / (1.0 + np.exp(-(logits - np.log(result.pos_weight))))
    np.testing.assert_allclose(a, b, atol=1e-6)
    np.testing.assert_allclose(ckpt.class_weights, result.pos_weight)
    np.testing.assert_allclose(ckpt.threshold, result.thresholds)
    config = json.loads((path / "config.json").read_text())

    def broken(edit):
        bad = tmp_path / f"bad{len(list(tmp_path.iterdir()))}"
        bad.mkdir()
        (bad / "model.safetensors").write_bytes((path / "model.safetensors").read_bytes())
        c = json.loads(json.dumps(config))
        edit(c)
        (bad / "config.json").write_text(json.dumps(c))
        return bad

    cases = [(lambda c: c.update(vocabulary=["brake", "go"]), "vocabulary"),
             (lambda c: c["layout"].update(map_points=16), "layout.map_points"),
             (lambda c: c["architecture"].update(hidden=48), "shape"),
             (lambda c: c["architecture"].update(encoder="transformer"), "another architecture"),
             (lambda c: c["architecture"].update(depth=3), "depth"),
             (lambda c: c.update(format=99), "format"),
             (lambda c: (c.pop("target"), c.update(format=2)), "target: missing"),
             (lambda c: c.update(target={"name": "said", "horizon_s": 4.0}), "target"),
             (lambda c: c["target"].pop("horizon_s"), "target"),
             (lambda c: c.update(thresholds={"brake": 0.5}), "thresholds"),
             (lambda c: c.pop("class_weights"), "class_weights: missing"),
             (lambda c: (c.pop("class_weights"), c.update(format=1)), "class_weights: missing"),
             (lambda c: c["class_weights"].update(brake=0.0), "class_weights"),
             (lambda c: c.update(speaking={"offsets": {"brake": 0.0}}), "speaking.offsets"),
             (lambda c: c.update(speaking={"offsets": dict.fromkeys(CATEGORIES, 0.0),
                                           "interval_s": -1.0}), "speaking: .*interval_s")]
    for edit, field in cases:
        with pytest.raises(CheckpointError, match=field):
            load_checkpoint(broken(edit))
    with pytest.raises(CheckpointError, match="not a coach checkpoint"):
        load_checkpoint(tmp_path / "nothing")
    # the rule it speaks by in the loop, with its offsets, comes back as written
    offsets = dict(zip(CATEGORIES, (-4.0, 0.0, -0.5, -0.25, -1.0)))
    spoken = load_checkpoint(save_checkpoint(result, tmp_path / "ruled", "digest",
                                             speaking={**coach_rule().to_dict(),
                                                       "offsets": offsets}))
    assert spoken.speaking == coach_rule()
    np.testing.assert_allclose(spoken.offsets, list(offsets.values()))
    np.testing.assert_allclose(Coach(spoken).offsets, list(offsets.values()))


def test_calibrated_outputs_give_back_the_probability_a_weighted_loss_inflates() -> None:
    # one logit per class fitted by the weighted loss to labels of known prevalence: its raw
    # sigmoid is w p / (w p + 1 - p), and only the calibrated output is p (a rare class with a
    # weight of 19 would otherwise read 0.5 at a prevalence of 0.05)
    rng = np.random.default_rng(3)
    prevalence = np.array([0.05, 0.5, 0.2, 0.2, 0.1])
    labels = (rng.uniform(size=(20_000, 5)) < prevalence).astype(np.float32)
    weights = pos_weights(labels)
    logit = torch.zeros(5, requires_grad=True)
    loss_fn = torch.nn.BCEWithLogitsLoss(pos_weight=torch.tensor(weights, dtype=torch.float32))
    optimiser = torch.optim.LBFGS([logit], max_iter=200)
    target = torch.from_numpy(labels)

    def closure():
        optimiser.zero_grad()
        loss = loss_fn(logit.expand_as(target), target)
        loss.backward()
        return loss

    optimiser.step(closure)
    with torch.no_grad():
        raw = torch.sigmoid(logit).numpy()
        calibrated_p = calibrated(logit, weights).numpy()
    seen = labels.mean(axis=0)
    np.testing.assert_allclose(calibrated_p, seen, atol=2e-3)
    assert raw[0] > 0.4 and abs(raw[0] - seen[0]) > 0.3


def test_the_calibration_error_is_the_gap_between_probability_and_frequency() -> None:
    rng = np.random.default_rng(4)
    probs = rng.uniform(size=(50_000, 5))
    labels = (rng.uniform(size=probs.shape) < probs).astype(int)  # true to their word
    labels[:, 2] = rng.uniform(size=50_000) < 0.1  # category 2 said at any probability
    probs[:, 2] = 0.9
    errors = calibration_errors(probs, labels)
    assert max(errors[k] for k in (0, 1, 3, 4)) < 0.02
    assert errors[2] == pytest.approx(0.8, abs=0.01)


def test_thresholds_are_chosen_per_category_for_its_own_f1() -> None:
    rng = np.random.default_rng(2)
    labels = (rng.uniform(size=(2000, 5)) < 0.3).astype(int)
    # category 0 is separable at 0.7, category 3 at 0.3; the rest are noise
    probs = rng.uniform(0.0, 1.0, size=labels.shape)
    probs[:, 0] = np.where(labels[:, 0] == 1, rng.uniform(0.72, 1.0, 2000),
                           rng.uniform(0.0, 0.68, 2000))
    probs[:, 3] = np.where(labels[:, 3] == 1, rng.uniform(0.32, 1.0, 2000),
                           rng.uniform(0.0, 0.28, 2000))
    th = choose_thresholds(probs, labels)
    assert th[0] == pytest.approx(0.7) and th[3] == pytest.approx(0.3)
    assert np.all((th >= 0.1) & (th <= 0.9))


def test_the_coach_speaks_its_most_probable_category_by_the_oracles_rule(trained) -> None:
    _, _, result = trained
    coach = Coach(_checkpoint(result), n_cars=2)
    rule, oracle = coach.speaking.cfg, OracleSettings().speaking
    assert (rule.interval_s, rule.min_gap_s, rule.bar_step, rule.start_bar) == \
        (oracle.interval_s, oracle.min_gap_s, oracle.bar_step, oracle.start_bar) == \
        (4.0, 1.5, 0.3, 1.0)
    probs = np.array([[0.2, 0.7, 0.9, 0.1, 0.0], [0.25, 0.2, 0.1, 0.1, 0.1]])
    first: dict[int, float] = {}
    for k in range(300):  # 10 Hz from t = 10 s
        for ins in coach.choose(probs, 10.0 + 0.1 * k):
            first.setdefault(ins.car, ins.t_s - 10.0)
            if ins.car == 0:
                assert (ins.category, ins.source) == ("stay_left", "model")
                assert ins.probabilities == pytest.approx(tuple(probs[0]))
    # car 0's odds of 9 clear the starting bar of 1 at once; car 1's of 1/3 once its bar has
    # fallen by bar_step for each mean interval of silence, ln 3 / 0.3 of them
    assert first[0] == pytest.approx(0.0)
    assert first[1] == pytest.approx(np.log(3.0) / rule.bar_step * rule.interval_s, abs=0.11)
    # within the minimum gap a car says nothing, however sure; past it, it can speak again
    sure = np.array([[0.999, 0.0, 0.0, 0.0, 0.0]] * 2)
    assert [i.car for i in coach.choose(sure, 50.0)] == [0, 1]
    assert coach.choose(sure, 51.4) == []
    assert [i.car for i in coach.choose(sure, 51.5)] == [0, 1]
    # a car no word may go to hears nothing
    assert [i.car for i in coach.choose(sure, 53.0, quiet=np.array([True, False]))] == [1]
    with pytest.raises(ValueError, match="shape"):
        coach.choose(probs[:1], 80.0)


def test_the_coach_speaks_at_the_oracles_mean_rate(trained) -> None:
    _, _, result = trained
    coach = Coach(_checkpoint(result), n_cars=50)
    rng = np.random.default_rng(5)
    spoken, seconds = 0, 600.0
    for k in range(int(seconds * 10)):
        spoken += len(coach.choose(rng.uniform(size=(50, 5)) ** 3, 0.1 * k))
    interval = 50 * seconds / spoken
    assert interval == pytest.approx(4.0, rel=0.1)


def _checkpoint(result):
    from coach.checkpoint import Checkpoint

    return Checkpoint(result.net, result.norm, 0.5, {}, result.pos_weight)


def test_normaliser_round_trips() -> None:
    rng = np.random.default_rng(0)
    n = Normaliser.fit(rng.standard_normal((50, HISTORY_STEPS, len(HISTORY_FEATURES))) * 3 + 1,
                       rng.standard_normal((50, 4)), rng.standard_normal((50, 4, 8, 3)) * 40)
    m = Normaliser.from_dict(json.loads(json.dumps(n.to_dict())))
    np.testing.assert_allclose(m.history_std, n.history_std)
    assert m.position_scale_m == n.position_scale_m
    assert m.line_speed_std_mps == n.line_speed_std_mps
    p = rng.standard_normal((5, 4, 8, 3)) * 30
    scaled = n.polylines(p)  # positions by one length, the line's speed standardised
    np.testing.assert_allclose(scaled[..., :2] * n.position_scale_m, p[..., :2], rtol=1e-5)
    np.testing.assert_allclose(scaled[..., 2] * n.line_speed_std_mps + n.line_speed_mean_mps,
                               p[..., 2], rtol=1e-4, atol=1e-4)
    s = rng.standard_normal((5, 4))
    np.testing.assert_allclose(n.skill_back(n.skill(s)), s, atol=1e-5)
