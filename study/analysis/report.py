"""A study's report folder: the paper's two figures, a table per phase and outcome, the study file and the software version, as ``report.md`` and ``report.html``.

The report is built once as a list of blocks (headings, paragraphs, tables, figures, code) and
written out twice, as Markdown and as a standalone HTML page beside the figures' PNGs, so the two
never say different things.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from coach.instructions import AT_LIMIT_MPS2, CATEGORIES, SLIDING_RAD
from study.analysis.outcomes import (LABELS, OUTCOMES, SPIN_APART_S, SPIN_MIN_MPS, SPIN_RAD,
                                     WORD_STATES, Trials)
from study.analysis.statistics import (POWER_CAP, Ordering, PairedComparison, Slope, compare,
                                      effect_slope, mean_interval, paired_compare,
                                      rank_correlation)
from study.experiment.protocol import COACHED_PHASE, PHASES, StudyConfig
from tracks.corners import Corners
from tracks.racing_line import RacingLine
from tracks.files import atomic_output, atomic_write_text

FIGURES = {"lap_time": "lap_time.png", "out_of_bounds": "out_of_bounds.png"}
PHASE_COLOURS = {"practice": "0.93", "training": "#dbe9f6", "retention": "0.93"}


@dataclass
class Block:
    kind: str  # "h1", "h2", "p", "list", "table", "figure", "code"
    content: object


EARLY_TRAINING_LAPS = 4  # a paired study also compares the first laps of training


def windows(cfg: StudyConfig) -> tuple[str, ...]:
    """The stretches of laps compared: the phases, and (paired, with more training laps than
    that) the first ``EARLY_TRAINING_LAPS`` of training."""
    early = (f"{COACHED_PHASE} 1-{EARLY_TRAINING_LAPS}",) \
        if cfg.paired and cfg.training > EARLY_TRAINING_LAPS else ()
    return PHASES[:2] + early + PHASES[2:]


def _paired_rows(cfg: StudyConfig, trials: Trials, group: str) -> np.ndarray:
    """The rows of ``group``, one per subject in the control's order (a subject missing there
    is -1)."""
    where = {int(s): k for k, (s, g) in enumerate(zip(trials.subject, trials.group))
             if g == group}
    control = [int(s) for s, g in zip(trials.subject, trials.group) if g == cfg.control]
    return np.array([where.get(s, -1) for s in control], dtype=int)


def _pick(values: np.ndarray, rows: np.ndarray) -> np.ndarray:
    return np.where(rows >= 0, values[np.maximum(rows, 0)], np.nan)


def comparisons(cfg: StudyConfig, trials: Trials) -> dict[tuple[str, str, str], object]:
    """(group, outcome, window) -> the group against the control, for every other group: a
    ``Comparison`` between subjects, a ``PairedComparison`` within them (paired)."""
    if cfg.paired:
        return _paired_comparisons(cfg, trials)
    out = {}
    control = trials.group == cfg.control
    for k, g in enumerate(cfg.groups):
        if g.name == cfg.control:
            continue
        mine = trials.group == g.name
        for outcome in OUTCOMES:
            values = getattr(trials, outcome)
            for j, phase in enumerate(PHASES):
                means = trials.phase_means(outcome, phase)
                cols = trials.phase == phase
                out[(g.name, outcome, phase)] = compare(
                    means[mine], means[control], values[mine][:, cols], values[control][:, cols],
                    seed=cfg.seed * 1000 + 100 * k + 10 * OUTCOMES.index(outcome) + j)
    return out


def _paired_comparisons(cfg: StudyConfig, trials: Trials) -> dict:
    out = {}
    for k, g in enumerate(cfg.groups):
        if g.name == cfg.control:
            continue
        # each against its own control (an ablation's coached group against its uncoached one)
        control = _paired_rows(cfg, trials, cfg.control_of(g))
        mine = _paired_rows(cfg, trials, g.name)
        for i, outcome in enumerate(OUTCOMES):
            for j, window in enumerate(windows(cfg)):
                means = trials.window_means(outcome, window)
                out[(g.name, outcome, window)] = paired_compare(
                    _pick(means, mine), _pick(means, control),
                    seed=cfg.seed * 1000 + 100 * k + 10 * i + j)
    return out


def slopes(cfg: StudyConfig, trials: Trials) -> dict[str, Slope]:
    """Paired studies: each group's training effect on the normalised lap time against the
    subjects' practice pace (their mean practice lap time under the control, s)."""
    control = _paired_rows(cfg, trials, cfg.control)
    pace = _pick(trials.phase_means("lap_time_s", PHASES[0]), control)
    training = trials.window_means("lap_time", COACHED_PHASE)
    out = {}
    for k, g in enumerate(cfg.groups):
        if g.name != cfg.control:
            d = _pick(training, _paired_rows(cfg, trials, g.name)) - \
                _pick(training, _paired_rows(cfg, trials, cfg.control_of(g)))
            out[g.name] = effect_slope(d, pace, seed=cfg.seed * 1000 + 7 * k)
    return out


# how much a teacher's categories say of the student, for the ordering by accuracy: the oracle's
# share kept, and nothing for a placebo at random moments
PLACEBO_ACCURACY = 0.0


def _training_effects(cfg: StudyConfig, trials: Trials, names: list[str]) -> np.ndarray:
    """[subjects, groups] each subject's paired training effect on the normalised lap time
    under each of ``names`` against the control."""
    control = _paired_rows(cfg, trials, cfg.control)
    training = trials.window_means("lap_time", COACHED_PHASE)
    return np.column_stack([_pick(training, _paired_rows(cfg, trials, name))
                            - _pick(training, control) for name in names]) \
        if names else np.zeros((control.size, 0))


def accuracy_order(cfg: StudyConfig, trials: Trials) -> tuple[list[str], list[float], Ordering]:
    """Paired studies with three or more oracle accuracies and placebos: the groups, their
    accuracies, and the rank correlation of accuracy with the training effect on the
    normalised lap time (negative: the more accurate, the faster)."""
    chosen = [(g.name, g.accuracy if g.condition == "oracle" else PLACEBO_ACCURACY)
              for g in cfg.groups if g.name != cfg.control and g.gamma == 0.0
              and g.condition in ("oracle", "random") and not g.knows_signs
              and cfg.control_of(g) == cfg.control]
    effects = _training_effects(cfg, trials, [n for n, _ in chosen])
    levels = np.array([a for _, a in chosen])
    return [n for n, _ in chosen], list(levels), rank_correlation(effects, levels, cfg.seed)


def _trained_coach(condition: str) -> bool:
    return condition.split(":")[0] in ("model", "placebo")


def teacher_words(cfg: StudyConfig, trials: Trials, line: RacingLine, track_length_m: float
                  ) -> dict[str, dict]:
    """Per group that spoke in training (the ablation's words tell its students nothing): its
    words, how many the oracle replayed on the same states judged the same at that moment
    (``study.analysis.teacher_accuracy``), its mix of words and their median interval."""
    from study.analysis.teacher_accuracy import words_right

    spoke = [g for g in cfg.groups if g.condition != "none" and not g.knows_signs]
    rows = {g.name: np.flatnonzero(trials.group == g.name) for g in spoke}
    counted = iter(words_right([trials.log_path[i] for g in spoke for i in rows[g.name]], line,
                               track_length_m))
    out = {}
    for g in spoke:
        words = right = 0
        mix = dict.fromkeys(CATEGORIES, 0)
        gaps = []
        for i in rows[g.name]:
            w, r = next(counted)
            words, right = words + w, right + r
            for k, v in trials.instructions[i].items():
                mix[k] = mix.get(k, 0) + v
            gaps.append(np.diff(np.sort(np.asarray(trials.word_s[i], dtype=float))))
        gaps = np.concatenate(gaps) if gaps else np.zeros(0)
        out[g.name] = {"words": words, "right": right,
                       "accuracy": right / words if words else float("nan"),
                       "mix": {k: v / max(sum(mix.values()), 1) for k, v in mix.items()},
                       "median_interval_s": float(np.median(gaps)) if gaps.size else float("nan")}
    return out


def figure(cfg: StudyConfig, trials: Trials, outcome: str, path: Path) -> None:
    """One outcome per trial: each group's mean with its 95% band, the phases shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    values = getattr(trials, outcome)
    trial = np.arange(1, cfg.laps + 1)
    fig, ax = plt.subplots(figsize=(7.5, 4.2), layout="constrained")
    start = 0.5
    for phase, laps in zip(PHASES, (cfg.practice, cfg.training, cfg.retention)):
        ax.axvspan(start, start + laps, color=PHASE_COLOURS[phase], zorder=0)
        ax.text(start + laps / 2, 1.0, phase, transform=ax.get_xaxis_transform(), ha="center",
                va="bottom", fontsize=9)
        start += laps
    for g in cfg.groups:
        rows = values[trials.group == g.name]
        stats = np.array([mean_interval(rows[:, k]) for k in range(cfg.laps)])
        line, = ax.plot(trial, stats[:, 0], marker="o", ms=3,
                        label=f"{g.name} ({g.condition}, n = {rows.shape[0]})")
        ax.fill_between(trial, stats[:, 1], stats[:, 2], color=line.get_color(), alpha=0.2,
                        lw=0)
    ax.set_xlim(0.5, cfg.laps + 0.5)
    ax.set_xticks(trial)
    ax.set_xlabel("trial (lap)")
    ax.set_ylabel(LABELS[outcome])
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=130)
    plt.close(fig)


def _laps(n: int) -> str:
    return f"{n} lap" if n == 1 else f"{n} laps"


def _num(x: float, digits: int = 4) -> str:
    if not math.isfinite(x):
        return "n/a" if math.isnan(x) else (f"> {POWER_CAP:,}" if x > 0 else "-inf")
    return f"{x:+.{digits}f}" if digits else f"{x:.0f}"


def _p(p: float) -> str:
    return "n/a" if not math.isfinite(p) else (f"{p:.3f}" if p >= 0.001 else f"{p:.1e}")


def blocks(cfg: StudyConfig, trials: Trials, results: dict, version: str,
           wall_s: float | None, corners: Corners | None = None,
           line: RacingLine | None = None) -> list[Block]:
    """The report's content; with the track's ``corners``, its offs counted corner by
    corner too, and with its racing ``line`` as well, which edge each went over and how fast."""
    if cfg.paired:
        people = ", ".join(f"{g.name} ({g.condition})" for g in cfg.groups)
        who = (f"{cfg.subjects} proxy subjects sampled with seed {cfg.seed}, their skills "
               f"stratified over {cfg.skill_low:g} to {cfg.skill_high:g} (0 novice, 1 "
               f"intermediate), each driven under every condition from the same initial state "
               f"with the same seeds (a paired design): {people}.")
        method = ("Per stretch of laps, each subject contributes its mean under a condition and "
                  "under the control; the difference is the mean of the subjects' differences "
                  "(condition minus control), with a percentile bootstrap 95% interval over "
                  "subjects, Cohen's d_z and a two-sided sign-flip permutation test.")
    else:
        people = ", ".join(f"{g.name} ({g.condition}, {g.subjects})" for g in cfg.groups)
        who = (f"{cfg.subjects} proxy subjects sampled with seed {cfg.seed} (skill "
               f"{cfg.skill_low:g} to {cfg.skill_high:g}, 0 novice, 1 intermediate) and "
               f"assigned at random to groups: {people}.")
        method = ("Per phase, each subject contributes its mean over the phase's laps. "
                  "Difference: group minus control, with a percentile bootstrap 95% interval; "
                  "Hedges' g; a two-sided permutation test of the difference; a mixed-effects "
                  "model over every trial of the phase (outcome ~ group, random intercept per "
                  "subject); and the subjects per group a t-test needs to detect the observed g "
                  "at 80% power, 5% significance.")
    out = [Block("h1", f"Study {cfg.name}"), Block("p", (
        f"{who} Track {cfg.track}, vehicle {cfg.vehicle}. Phases: "
        f"practice {_laps(cfg.practice)}, training {_laps(cfg.training)} (the coach speaks), "
        f"retention {_laps(cfg.retention)} (nobody speaks). Each trial is one lap; trial 1 starts from rest. "
        f"Every group is compared with the control group {cfg.control!r}" + "".join(
            f"; {g.name} with {g.control!r}" for g in cfg.groups if g.control) + "." + (
            " Groups marked knows_signs are the ablation: their students are handed what the "
            "oracle would say as knowledge of their errors' signs, in every lap, so that no "
            "coach can tell them anything new." if any(g.knows_signs for g in cfg.groups)
            else ""))),
        Block("list", [
            f"trackcoach {version}; study digest {cfg.digest()}; written "
            f"{datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}"
            + (f"; driven in {wall_s:.0f} s" if wall_s is not None else ""),
            "Outcomes are normalised per subject: the lap time as a ratio to the subject's own "
            "practice mean, the time out of bounds (two or more wheels off) as its difference "
            "from the subject's practice mean, in percentage points. Practice is thus each "
            "subject's baseline: its phase means are 1 and 0 by construction.",
            "A lap the car did not finish in the simulation is missing, not zero; a subject "
            "without a finished lap in a phase is left out of that phase's comparison.",
            method]),
        Block("h2", "Figures")]
    for outcome in OUTCOMES:
        out.append(Block("figure", (FIGURES[outcome], LABELS[outcome] + " per trial, each "
                                    "group's mean with its 95% interval")))
    if cfg.paired:
        out += _paired_tables(cfg, trials, results)
    else:
        out += _between_tables(cfg, results)
    if line is not None and corners is not None and trials.log_path is not None and any(
            g.condition != "none" and not g.knows_signs for g in cfg.groups):
        out += _teacher_blocks(cfg, trials, results, line, corners.length_m)
    if trials.offs is not None:
        out += [Block("h2", "Offs in training and the words before them"),
                Block("table", _off_rows(cfg, trials)),
                Block("p", "Per group, over its subjects' training laps: the offs (two or more "
                           "wheels off, after at least a second with fewer), and how long "
                           "before each the last word it heard came (a student acts on a word "
                           "after its latency, 0.5 to 0.8 s). By chance: the share of training "
                           "time that lies within a second after a word, the share of offs "
                           "that would fall there if words had nothing to do with offs.")]
    if trials.off_s_m is not None and corners is not None:
        out += [Block("h2", "Offs in training by corner"),
                Block("table", _off_corner_rows(cfg, trials, corners)),
                Block("p", "Per group, over its subjects' training laps: the offs (as above) by "
                           "the corner whose section they lie in, from that corner's braking "
                           "point to the next one's; corners numbered from 0 in lap order, "
                           "each with its apex (m along the lap).")]
    if trials.off_n_m is not None and corners is not None and line is not None:
        out += [Block("h2", "Offs in training: which edge, how fast"),
                Block("table", _off_how_rows(cfg, trials, corners, line)),
                Block("p", "Per group, over its subjects' training laps: the offs (as above) by "
                           "the edge the car went over, the outside of the corner whose section "
                           "they lie in (running wide) or its inside, and the car's speed as it "
                           "went over against the racing line's speed at that station: the "
                           "median ratio, and how many went off slower than the line (a teacher "
                           "that judges a student against the line cannot call those too "
                           "fast).")]
    if trials.off_duration_s is not None:
        out += [Block("h2", "Offs in training: how long off the road"),
                Block("table", _off_long_rows(cfg, trials)),
                Block("p", "Per group, over its subjects' training laps: the offs (as above), the "
                           "time they kept the car off the road (two or more wheels off, from "
                           "each off's onset to the next's), its median and longest per off, "
                           f"the offs of {LONG_OFF_S:g} s or more and their share of that time, "
                           "and the farthest from the centre line a car went: a few long "
                           "excursions onto the grass can make up most of a group's time out of "
                           "bounds.")]
    if trials.spins is not None:
        out += [Block("h2", "Spins in training and the words before them"),
                Block("table", _spin_rows(cfg, trials)),
                Block("p", "Per group, over its subjects' training laps: the spins (the car's "
                           f"sideslip over {SPIN_RAD:g} rad faster than {SPIN_MIN_MPS:g} m/s, a "
                           f"new one {SPIN_APART_S:g} s after the last), and the words its "
                           "students heard by what they were doing as they heard them: the car "
                           "sliding (sideslip over the teachers' "
                           f"{SLIDING_RAD:g} rad), else at its limit (the logged combined "
                           f"acceleration at or above the teachers' {AT_LIMIT_MPS2:.2f} m/s^2; "
                           "no teacher speaks to a car that slides or is at its limit, which "
                           "it feels over a tenth of a second), else a foot on "
                           "the brake, else neither; in brackets, how many of those words a "
                           f"spin followed within {SPIN_AFTER_S:g} s; and the spins in "
                           "retention, where nobody speaks. A word takes a moment's "
                           "attention whatever it says: where it falls says what it can "
                           "cost; a spin in retention comes from what the students learnt.")]
    out += [Block("h2", "Laps not finished"), Block("table", _missing_rows(cfg, trials)),
            Block("p", "Per group: the laps its subjects did not finish in the simulation, the "
                       "runs the simulation declared diverged (the car left it: every lap from "
                       "there on is missing), and the laps missing from runs it did not (a log "
                       "cut short).")]
    out += [Block("h2", "Subjects"), Block("table", _subject_rows(cfg, trials)),
            Block("p", "Lap times in seconds, trial 1 first; * a lap not finished in the "
                       "simulation; the last column counts the instructions heard.")]
    out += [Block("h2", "Study file"), Block("code", cfg.source.rstrip() or "(defaults)")]
    return out


def per_trial(cfg: StudyConfig, trials: Trials, group: str
              ) -> list[tuple[int, PairedComparison, float]]:
    """``group`` against its control trial by trial over the coached and retention phases:
    (trial number from 1, the paired comparison of the normalised lap time, the median of the
    subjects' differences)."""
    g = next(x for x in cfg.groups if x.name == group)
    mine, control = _paired_rows(cfg, trials, group), _paired_rows(cfg, trials, cfg.control_of(g))
    out = []
    for lap in np.flatnonzero(trials.phase != PHASES[0]):
        a, b = _pick(trials.lap_time[:, lap], mine), _pick(trials.lap_time[:, lap], control)
        both = np.isfinite(a) & np.isfinite(b)
        out.append((int(lap) + 1, paired_compare(a, b, seed=cfg.seed * 1000 + int(lap)),
                    float(np.median(a[both] - b[both])) if both.any() else math.nan))
    return out


def _per_trial_blocks(cfg: StudyConfig, trials: Trials) -> list[Block]:
    laps = np.flatnonzero(trials.phase != PHASES[0])
    if laps.size == 0:
        return []
    rows = [["condition", "against", "statistic",
             *(f"trial {k + 1} ({trials.phase[k]})" for k in laps)]]
    for g in cfg.groups:
        if g.name == cfg.control:
            continue
        each = per_trial(cfg, trials, g.name)
        rows.append([g.name, cfg.control_of(g), "mean [95% CI]",
                     *(f"{_num(c.difference)} [{_num(c.ci_low)}, {_num(c.ci_high)}]"
                       for _, c, _ in each)])
        rows.append([g.name, cfg.control_of(g), "median", *(_num(m) for _, _, m in each)])
    return [Block("h2", "Within subjects, trial by trial: normalised lap time"),
            Block("table", rows),
            Block("p", "Per trial of the coached and retention phases, the subjects' paired "
                       "differences (condition minus control): their mean with its bootstrap "
                       "95% interval over subjects, and their median. A lap with a long "
                       "excursion off the road moves one subject's difference by several "
                       "percent, and with it the mean of a few subjects; the median shows the "
                       "typical subject. The comparisons above are of the means.")]


def _paired_tables(cfg: StudyConfig, trials: Trials, results: dict) -> list[Block]:
    out = []
    for outcome in OUTCOMES:
        out.append(Block("h2", f"Within subjects: {LABELS[outcome]}"))
        rows = [["laps", "condition", "against", "subjects", "condition mean",
                 "control mean", "paired difference", "95% CI", "Cohen d_z", "sign-flip p"]]
        for g in cfg.groups:
            if g.name == cfg.control:
                continue
            for window in windows(cfg):
                c = results[(g.name, outcome, window)]
                rows.append([window, g.name, cfg.control_of(g), str(c.n), _num(c.mean_treated),
                             _num(c.mean_control), _num(c.difference),
                             f"[{_num(c.ci_low)}, {_num(c.ci_high)}]", _num(c.cohen_dz, 2),
                             _p(c.sign_flip_p)])
        out.append(Block("table", rows))
    out += _per_trial_blocks(cfg, trials)
    out.append(Block("h2", "The training effect against skill"))
    rows = [["condition", "subjects", "slope per s of practice lap time", "95% CI"]]
    for name, sl in slopes(cfg, trials).items():
        rows.append([name, str(sl.n), _num(sl.slope, 5),
                     f"[{_num(sl.ci_low, 5)}, {_num(sl.ci_high, 5)}]"])
    out += [Block("table", rows), Block("p", (
        "Each subject's paired difference in normalised lap time over training against its "
        "mean practice lap time under the control (s): a negative slope means the condition "
        "helps slower subjects more."))]
    names, levels, order = accuracy_order(cfg, trials)
    if len(set(levels)) >= 3:
        out.append(Block("h2", "The training effect ordered by accuracy"))
        out.append(Block("table", [
            ["conditions (accuracy)", "subjects", "Spearman rho", "95% CI"],
            [", ".join(f"{n} ({a:g})" for n, a in zip(names, levels)), str(order.n),
             _num(order.rho, 2), f"[{_num(order.ci_low, 2)}, {_num(order.ci_high, 2)}]"]]))
        out.append(Block("p", (
            "Rank correlation of each condition's accuracy (the share of the oracle's categories "
            f"kept; a placebo at random moments {PLACEBO_ACCURACY:g}) with its mean paired "
            "difference in normalised lap time over training, bootstrapped over subjects: -1 "
            "when every step up in accuracy makes the subjects faster.")))
    return out


def _teacher_blocks(cfg: StudyConfig, trials: Trials, results: dict, line: RacingLine,
                    track_length_m: float) -> list[Block]:
    """What each teacher said and how right it was; in a paired study with the oracle's
    accuracy controls, where each trained coach's effect lies on their dose-response."""
    from study.analysis.teacher_accuracy import dose_response

    said = teacher_words(cfg, trials, line, track_length_m)
    rows = [["group", "words", "right by the oracle's judgement", *CATEGORIES,
             "median interval, s"]]
    for name, w in said.items():
        rows.append([name, str(w["words"]), f"{w['right']} ({100 * w['accuracy']:.1f}%)",
                     *(f"{100 * w['mix'][k]:.1f}%" for k in CATEGORIES),
                     f"{w['median_interval_s']:.2f}"])
    out = [Block("h2", "What the teachers said in training"), Block("table", rows),
           Block("p", "Per group, over its subjects' training laps: its words; how many of them "
                      "the oracle, replayed on the same logged states, judged the same at that "
                      "moment (its latest decision at or before the word named that category, "
                      "with an error to speak of); the share of each category; and the median "
                      "interval between a subject's words.")]
    names, _, _ = accuracy_order(cfg, trials)
    coaches = [g for g in cfg.groups if _trained_coach(g.condition) and not g.knows_signs
               and g.name in said and cfg.paired and cfg.control_of(g) == cfg.control]
    levels = [said[n]["accuracy"] for n in names if n in said]
    if not coaches or len(set(levels)) < 2:
        return out
    effects = _training_effects(cfg, trials, [n for n in names if n in said])
    rows = [["condition", "measured accuracy", "training effect", "95% CI",
             "the controls' line there", "95% band", "inside the band"]]
    for g in coaches:
        at = said[g.name]["accuracy"]
        dr = dose_response(effects, np.array(levels), at, seed=cfg.seed)
        c = results[(g.name, "lap_time", COACHED_PHASE)]
        inside = dr.ci_low <= c.difference <= dr.ci_high
        rows.append([g.name, f"{100 * at:.1f}%", _num(c.difference),
                     f"[{_num(c.ci_low)}, {_num(c.ci_high)}]", _num(dr.predicted),
                     f"[{_num(dr.ci_low)}, {_num(dr.ci_high)}]", "yes" if inside else "no"])
    out += [Block("h2", "The trained coach on the accuracy dose-response"), Block("table", rows),
            Block("p", "The controls (" + ", ".join(
                f"{n} {100 * said[n]['accuracy']:.1f}%" for n in names if n in said) + ", at "
                "the accuracy measured as above) give a least-squares line of the paired "
                "training effect on the normalised lap time against accuracy, bootstrapped "
                "over subjects; read at the trained coach's measured accuracy, its 95% band is "
                "where the coach's effect lies if what it says is what helps.")]
    return out


def _between_tables(cfg: StudyConfig, results: dict) -> list[Block]:
    out = []
    for outcome in OUTCOMES:
        out.append(Block("h2", f"Per phase: {LABELS[outcome]}"))
        rows = [["phase", "group", "subjects", "group mean", "control mean", "difference",
                 "95% CI", "Hedges g", "permutation p", "mixed-effects p",
                 "subjects per group for 80% power"]]
        for g in cfg.groups:
            if g.name == cfg.control:
                continue
            for phase in PHASES:
                c = results[(g.name, outcome, phase)]
                rows.append([phase, g.name, f"{c.n_treated} vs {c.n_control}",
                             _num(c.mean_treated), _num(c.mean_control), _num(c.difference),
                             f"[{_num(c.ci_low)}, {_num(c.ci_high)}]",
                             _num(c.hedges_g, 2), _p(c.permutation_p), _p(c.mixed_p),
                             _num(c.subjects_for_power, 0)])
        out.append(Block("table", rows))
    return out


def _missing_rows(cfg: StudyConfig, trials: Trials) -> list[list[str]]:
    rows = [["group", "laps", "laps not finished", "runs diverged", "laps missing otherwise"]]
    diverged = np.zeros(trials.subject.size, bool) if trials.diverged is None else trials.diverged
    for g in cfg.groups:
        mine = trials.group == g.name
        missing = np.isnan(trials.lap_time_s[mine]).sum(axis=1)
        rows.append([g.name, str(g.subjects * cfg.laps),
                     str(int(missing.sum() + (g.subjects - mine.sum()) * cfg.laps)),
                     str(int(diverged[mine].sum())), str(int(missing[~diverged[mine]].sum()))])
    return rows


OFF_BINS_S = (0.0, 1.0, 2.0, 4.0)  # the stretches after a word an off is counted in


def _pooled(trials: Trials, name: str, rows: np.ndarray) -> np.ndarray:
    """One per-row list of ``trials`` (``offs``, ``off_s_m``, ...) pooled over ``rows``."""
    return np.concatenate([np.zeros(0), *(getattr(trials, name)[k] for k in rows)])


def _off_rows(cfg: StudyConfig, trials: Trials) -> list[list[str]]:
    bins = [f"{a:g} to {b:g} s after a word" for a, b in zip(OFF_BINS_S, OFF_BINS_S[1:])]
    rows = [["group", "offs", "offs per subject", *bins, "later or no word",
             "within 1 s by chance"]]
    for g in cfg.groups:
        mine = np.flatnonzero(trials.group == g.name)
        since = _pooled(trials, "offs", mine)
        counts = np.histogram(since[np.isfinite(since)], bins=OFF_BINS_S)[0]
        later = since.size - int(counts.sum())
        # the time within a second after any word (overlaps counted once)
        soon = 0.0
        for k in mine:
            words = np.sort(trials.word_s[k])
            if words.size:
                soon += float(np.sum(np.minimum(np.diff(words), 1.0)) + 1.0)
        driven = float(np.sum(trials.training_s[mine]))
        rows.append([g.name, str(since.size), _num(since.size / max(mine.size, 1), 2),
                     *(str(int(c)) for c in counts), str(later),
                     f"{100.0 * soon / driven:.0f}%" if driven > 0 else "n/a"])
    return rows


def _off_corner_rows(cfg: StudyConfig, trials: Trials, corners: Corners
                     ) -> list[list[str]]:
    rows = [["group", *(f"corner {k} (apex {corners.apex_s_m[k]:.0f} m)"
                        for k in range(corners.count))]]
    for g in cfg.groups:
        mine = np.flatnonzero(trials.group == g.name)
        s = _pooled(trials, "off_s_m", mine)
        counts = np.bincount(corners.section(s), minlength=corners.count)
        rows.append([g.name, *(str(int(c)) for c in counts)])
    return rows


SPIN_AFTER_S = 3.0  # a spin this soon after a word is counted after it


def _spin_rows(cfg: StudyConfig, trials: Trials) -> list[list[str]]:
    rows = [["group", "spins", "spins per subject",
             *(f"words heard {name} (a spin within {SPIN_AFTER_S:g} s)"
               for name in WORD_STATES), "spins in retention"]]
    for g in cfg.groups:
        mine = np.flatnonzero(trials.group == g.name)
        spins = sum(trials.spins[k].size for k in mine)
        heard = np.zeros(len(WORD_STATES), dtype=int)
        followed = np.zeros(len(WORD_STATES), dtype=int)
        for k in mine:
            words, state, spun = trials.word_s[k], trials.word_state[k], trials.spins[k]
            # the first spin at or after each word, within SPIN_AFTER_S of it
            soon = np.zeros(words.size, dtype=bool)
            if spun.size:
                nxt = np.minimum(np.searchsorted(spun, words, side="left"), spun.size - 1)
                soon = (spun[nxt] >= words) & (spun[nxt] - words <= SPIN_AFTER_S)
            heard += np.bincount(state, minlength=len(WORD_STATES))
            followed += np.bincount(state[soon], minlength=len(WORD_STATES))
        rows.append([g.name, str(spins), _num(spins / max(mine.size, 1), 2),
                     *(f"{h} ({f})" for h, f in zip(heard, followed)),
                     str(sum(trials.spins_retention[k].size for k in mine))])
    return rows


LONG_OFF_S = 10.0  # an off this long or longer is an excursion, not a wheel over an edge


def _off_long_rows(cfg: StudyConfig, trials: Trials) -> list[list[str]]:
    rows = [["group", "offs", "time off the road, s", "per off, median s", "longest, s",
             f"offs of {LONG_OFF_S:g} s or more", "their share of the time",
             "farthest from the centre line, m"]]
    for g in cfg.groups:
        mine = np.flatnonzero(trials.group == g.name)
        took, far = (_pooled(trials, name, mine) for name in ("off_duration_s", "off_far_m"))
        total = float(took.sum())
        long = took >= LONG_OFF_S
        rows.append([g.name, str(took.size), f"{total:.1f}",
                     *((f"{float(np.median(took)):.1f}", f"{float(took.max()):.1f}")
                       if took.size else ("n/a", "n/a")),
                     str(int(long.sum())),
                     f"{100.0 * float(took[long].sum()) / total:.0f}%" if total > 0 else "n/a",
                     f"{float(far.max()):.1f}" if far.size else "n/a"])
    return rows


def _off_how_rows(cfg: StudyConfig, trials: Trials, corners: Corners, line: RacingLine
                  ) -> list[list[str]]:
    rows = [["group", "offs", "over the outside edge", "over the inside edge",
             "speed against the line's (median)", "slower than the line"]]
    for g in cfg.groups:
        mine = np.flatnonzero(trials.group == g.name)
        s, n, v = (_pooled(trials, name, mine) for name in ("off_s_m", "off_n_m", "off_speed_mps"))
        # a left-hander's outside is its right (negative offsets)
        outside = np.sign(n) == -corners.direction[corners.section(s)]
        ratio = v / np.interp(s, line.s_m, line.vx_mps, period=corners.length_m)
        rows.append([g.name, str(s.size), str(int(outside.sum())), str(int((~outside).sum())),
                     f"{float(np.median(ratio)):.2f}" if s.size else "n/a",
                     str(int(np.sum(ratio < 1.0)))])
    return rows


def _subject_rows(cfg: StudyConfig, trials: Trials) -> list[list[str]]:
    rows = [["subject", "group", "profile", "lap times, s", "laps with wheels off",
             "instructions"]]
    for k in range(trials.subject.size):
        times = " ".join("*" if not math.isfinite(t) else f"{t:.1f}"
                         for t in trials.lap_time_s[k])
        off = int(np.sum(np.nan_to_num(trials.out_of_bounds_pct[k]) > 0))
        said = ", ".join(f"{c} {n}" for c, n in sorted(trials.instructions[k].items())) or "none"
        rows.append([str(trials.subject[k]), str(trials.group[k]), str(trials.profile[k]),
                     times, str(off), said])
    return rows


def to_markdown(content: list[Block]) -> str:
    lines = []
    for b in content:
        if b.kind == "h1":
            lines += [f"# {b.content}", ""]
        elif b.kind == "h2":
            lines += [f"## {b.content}", ""]
        elif b.kind == "p":
            lines += [str(b.content), ""]
        elif b.kind == "list":
            lines += [f"- {item}" for item in b.content] + [""]
        elif b.kind == "table":
            head, *rows = b.content
            lines += ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
            lines += ["| " + " | ".join(r) + " |" for r in rows] + [""]
        elif b.kind == "figure":
            src, caption = b.content
            lines += [f"![{caption}]({src})", "", f"*{caption}.*", ""]
        elif b.kind == "code":
            lines += ["```toml", str(b.content), "```", ""]
    return "\n".join(lines)


def to_html(content: list[Block], title: str) -> str:
    e = html.escape
    body = []
    for b in content:
        if b.kind in ("h1", "h2", "p"):
            body.append(f"<{b.kind}>{e(str(b.content))}</{b.kind}>")
        elif b.kind == "list":
            body.append("<ul>" + "".join(f"<li>{e(i)}</li>" for i in b.content) + "</ul>")
        elif b.kind == "table":
            head, *rows = b.content
            body.append("<table><thead><tr>" + "".join(f"<th>{e(h)}</th>" for h in head) +
                        "</tr></thead><tbody>" + "".join(
                            "<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>"
                            for r in rows) + "</tbody></table>")
        elif b.kind == "figure":
            src, caption = b.content
            body.append(f'<figure><img src="{e(src)}" alt="{e(caption)}">'
                        f"<figcaption>{e(caption)}</figcaption></figure>")
        elif b.kind == "code":
            body.append(f"<pre><code>{e(str(b.content))}</code></pre>")
    style = ("body{font-family:sans-serif;max-width:70em;margin:2em auto;padding:0 1em}"
             "table{border-collapse:collapse;margin:1em 0;font-size:90%}"
             "td,th{border:1px solid #bbb;padding:.25em .5em;text-align:left}"
             "th{background:#eee}img{max-width:100%}pre{background:#f6f6f6;padding:1em}")
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{e(title)}'
            f"</title><style>{style}</style></head><body>\n" + "\n".join(body) +
            "\n</body></html>\n")


def write_report(cfg: StudyConfig, trials: Trials, directory: str | Path, version: str,
                 wall_s: float | None = None, corners: Corners | None = None,
                 line: RacingLine | None = None) -> tuple[Path, dict]:
    """Write ``report.md``, ``report.html`` and the figures into ``directory``; returns the
    Markdown's path and the comparisons. ``corners``: the track's (``tracks.corners``), for the
    offs by corner; ``line``: the study's racing line, for how fast they went off."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    for outcome in OUTCOMES:
        figure(cfg, trials, outcome, directory / FIGURES[outcome])
    results = comparisons(cfg, trials)
    content = blocks(cfg, trials, results, version, wall_s, corners, line)
    md = directory / "report.md"
    atomic_write_text(md, to_markdown(content))
    atomic_write_text(directory / "report.html", to_html(content, f"Study {cfg.name}"))
    return md, results
