"""A population run's summary, read back from its logs: every lap, the flying laps against a reference, the practice curve, a histogram and what the teacher said.

The summary reads the logs' ``/lap`` topics back: every lap's time and share out of bounds; the
flying laps (lap 1 on) against a reference lap (the expert's best flying lap from its log, else
the racing line's); a practice curve (an exponential fitted to lap times normalised per student
by the student's own mean, so fast and slow students weigh alike) with the lap-to-lap noise about
it; a histogram of the flying laps; the teacher's rate and choices. Its files (``laps.csv``,
``population.md``, ``laps.png``) are written whole.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from study.experiment.population import PopulationConfig, PopulationError, log_path
from tracks.files import atomic_output, atomic_write_text

HISTOGRAM_BIN_PCT = 2.0  # width of a histogram bin, percent over the reference lap


@dataclass
class LapTable:
    """Every lap of every student, arrays over laps.

    Attributes:
      student: each lap's student name.
      lap: lap number, 0-based (0: the standing start).
      lap_time_s: lap time.
      out_of_bounds_fraction: share of the lap with two or more wheels off.
      valid: whether the lap counts.
    """

    student: np.ndarray
    lap: np.ndarray
    lap_time_s: np.ndarray
    out_of_bounds_fraction: np.ndarray
    valid: np.ndarray

    def flying(self) -> LapTable:
        keep = (self.lap >= 1) & self.valid
        return LapTable(*(getattr(self, f)[keep] for f in
                          ("student", "lap", "lap_time_s", "out_of_bounds_fraction", "valid")))


def read_laps(paths: list[Path]) -> LapTable:
    """The laps the logs hold (their ``/lap`` topics), the student named by each log's
    ``driver_profile`` metadata."""
    from sim.logs.reader import read_log

    cols: dict[str, list] = {"student": [], "lap": [], "lap_time_s": [],
                             "out_of_bounds_fraction": [], "valid": []}
    for path in paths:
        log = read_log(path)
        laps = log.topics.get("/lap")
        if laps is None:
            continue
        name = log.metadata.get("driver_profile", Path(path).stem)
        count = laps["lap"].size
        cols["student"] += [name] * count
        cols["lap"] += laps["lap"].tolist()
        cols["lap_time_s"] += laps["lap_time"].tolist()
        cols["out_of_bounds_fraction"] += laps["out_of_bounds_fraction"].tolist()
        cols["valid"] += laps["valid"].tolist()
    return LapTable(np.array(cols["student"], dtype=object), np.array(cols["lap"], dtype=int),
                    np.array(cols["lap_time_s"], dtype=float),
                    np.array(cols["out_of_bounds_fraction"], dtype=float),
                    np.array(cols["valid"], dtype=bool))


def read_instructions(paths: list[Path]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each log's spoken instructions (``/coach/instruction``): their times and categories."""
    from sim.logs.reader import read_log
    from sim.logs.schema import TOPIC_INSTRUCTION

    out = []
    for path in paths:
        topic = read_log(path).topics.get(TOPIC_INSTRUCTION)
        out.append((np.zeros(0), np.zeros(0, dtype=object)) if topic is None else
                   (np.asarray(topic["t"], dtype=float), np.asarray(topic["category"])))
    return out


def instruction_lines(spoken: list[tuple[np.ndarray, np.ndarray]], session_s: list[float]
                      ) -> list[str]:
    """The teacher's rate and choices over the sessions, as Markdown lines."""
    from coach.instructions import CATEGORIES

    count = sum(t.size for t, _ in spoken)
    if count == 0:
        return ["No instructions were spoken."]
    gaps = np.concatenate([np.diff(t) for t, _ in spoken if t.size > 1] or [np.zeros(0)])
    categories = np.concatenate([c for _, c in spoken])
    rate = sum(session_s) / count
    lines = [f"- {count} instructions over {sum(session_s):.0f} s of driving: one every "
             f"{rate:.2f} s per student; the shortest gap {gaps.min():.2f} s, the median "
             f"{np.median(gaps):.2f} s." if gaps.size else f"- {count} instructions.",
             "", "| category | instructions | share |", "| --- | --- | --- |"]
    for name in CATEGORIES:
        k = int(np.sum(categories == name))
        lines.append(f"| {name} | {k} | {k / count:.0%} |")
    return lines


def reference_lap_s(expert_log: str | Path | None, line_lap_s: float) -> tuple[float, str]:
    """The lap the students are measured against: the expert's best flying lap in its log, else
    the racing line's own lap time."""
    if expert_log is None:
        return line_lap_s, "the racing line"
    table = read_laps([Path(expert_log)]).flying()
    if table.lap_time_s.size == 0:
        raise PopulationError(f"{expert_log}: /lap: no valid flying lap to compare with")
    return float(table.lap_time_s.min()), f"the expert's best flying lap ({expert_log})"


@dataclass
class PracticeCurve:
    """The population's practice curve over flying laps: lap time / the student's own mean
    = ``asymptote`` + ``gain`` exp(-(lap - 1) / ``tau_laps``).

    Attributes:
      asymptote, gain, tau_laps: the fitted curve (normalised lap time).
      noise_pct: lap-to-lap spread about the curve (standard deviation of the residuals).
      robust_noise_pct: the same from the median absolute residual (offs and spins aside).
      median_s: the median lap time per flying lap (laps 1, 2, ...).
      improved_share: share of students whose last three flying laps average faster than their
        first three.
      spearman_rho, spearman_p: rank correlation of lap number with normalised lap time, and its
        p-value (a negative rho: laps get faster).
    """

    asymptote: float
    gain: float
    tau_laps: float
    noise_pct: float
    robust_noise_pct: float
    median_s: np.ndarray
    improved_share: float
    spearman_rho: float
    spearman_p: float


def practice_curve(table: LapTable) -> PracticeCurve:
    """Fit the practice curve to the flying laps of ``table``."""
    from scipy.optimize import curve_fit
    from scipy.stats import spearmanr

    fly = table.flying()
    if fly.lap.size < 4:
        raise PopulationError("population: too few flying laps for a practice curve")
    norm = np.empty_like(fly.lap_time_s)
    improved = []
    for name in np.unique(fly.student):
        own = fly.student == name
        norm[own] = fly.lap_time_s[own] / fly.lap_time_s[own].mean()
        times = fly.lap_time_s[own][np.argsort(fly.lap[own])]
        if times.size >= 6:
            improved.append(times[-3:].mean() < times[:3].mean())
    x = fly.lap.astype(float) - 1.0

    def curve(k, a, g, tau):
        return a + g * np.exp(-k / tau)

    (a, g, tau), _ = curve_fit(curve, x, norm, p0=(0.97, 0.06, 3.0),
                               bounds=([0.5, -1.0, 0.2], [1.5, 1.0, 100.0]))
    residual = norm - curve(x, a, g, tau)
    rho, p = spearmanr(fly.lap, norm)
    laps = np.unique(fly.lap)
    median = np.array([np.median(fly.lap_time_s[fly.lap == k]) for k in laps])
    robust = 1.4826 * np.median(np.abs(residual - np.median(residual)))
    return PracticeCurve(float(a), float(g), float(tau), float(100 * residual.std(ddof=3)),
                         float(100 * robust), median, float(np.mean(improved)) if improved else math.nan,
                         float(rho), float(p))


def median_per_lap(fly: LapTable) -> tuple[np.ndarray, np.ndarray]:
    """Each lap number and the median lap time over the students on it."""
    laps = np.unique(fly.lap)
    return laps, np.array([np.median(fly.lap_time_s[fly.lap == k]) for k in laps])


def practice_lines(curve: PracticeCurve) -> list[str]:
    return [
        f"- Lap time / the student's own mean = {curve.asymptote:.4f} + {curve.gain:.4f} "
        f"exp(-(lap - 1) / {curve.tau_laps:.2f}).",
        f"- Lap-to-lap noise about the curve: {curve.noise_pct:.2f}% (standard deviation), "
        f"{curve.robust_noise_pct:.2f}% robust (1.4826 x the median absolute residual: the "
        "spread of the ordinary laps, the offs aside).",
        "- Students whose last three flying laps beat their first three: " +
        ("n/a (under six flying laps)." if math.isnan(curve.improved_share) else
         f"{curve.improved_share:.0%}."),
        f"- Spearman rank correlation of lap number with normalised time: rho "
        f"{curve.spearman_rho:+.2f}, p = {curve.spearman_p:.1g}.",
        ""]


def histogram_lines(over_pct: np.ndarray, bin_pct: float = HISTOGRAM_BIN_PCT) -> list[str]:
    """A text histogram of lap times in percent over the reference lap (a run of three or more
    empty bins is one line)."""
    lo = math.floor(over_pct.min() / bin_pct) * bin_pct
    hi = math.ceil((over_pct.max() + 1e-9) / bin_pct) * bin_pct
    edges = np.arange(lo, hi + bin_pct / 2, bin_pct)
    counts, _ = np.histogram(over_pct, edges)
    lines, k = [], 0
    while k < counts.size:
        run = k
        while run < counts.size and counts[run] == 0:
            run += 1
        if run - k >= 3:
            lines.append(f"{edges[k]:+5.0f} to {edges[run]:+4.0f}%  (none)")
            k = run
            continue
        lines.append(f"{edges[k]:+5.0f} to {edges[k + 1]:+4.0f}%  {'#' * counts[k]} {counts[k]}")
        k += 1
    return lines


def lap_difference_lines(table: LapTable, against: LapTable) -> list[str]:
    """Per flying lap, the coached laps against the same students' uncoached ones (both valid)."""
    out = ["Lap times against the same students' uncoached laps:", "",
           "| flying lap | students | coached - uncoached, median s | mean s | coached faster |",
           "| --- | --- | --- | --- | --- |"]
    theirs = {(n, k): t for n, k, t, v in zip(against.student, against.lap, against.lap_time_s,
                                              against.valid) if v}
    for lap in sorted(set(table.lap[table.lap >= 1].tolist())):
        d = np.array([t - theirs[(n, k)] for n, k, t, v in zip(table.student, table.lap,
                                                              table.lap_time_s, table.valid)
                      if k == lap and v and (n, k) in theirs])
        if d.size:
            out.append(f"| {lap} | {d.size} | {np.median(d):+.2f} | {d.mean():+.2f} | "
                       f"{np.mean(d < 0):.0%} |")
    return out + [""]


def write_summary(cfg: PopulationConfig, directory: str | Path, logs: list[Path],
                  reference_s: float, reference_name: str,
                  against: str | Path | None = None) -> tuple[Path, PracticeCurve]:
    """``laps.csv``, ``population.md`` and ``laps.png`` (histogram and practice curve) in
    ``directory``, from the run's ``logs``; returns the Markdown's path and the curve. With
    ``against`` (the uncoached run of the same population), the summary also says what the
    instructions changed (``study.analysis.instruction_effects``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory = Path(directory)
    table = read_laps(logs)
    text = io.StringIO(newline="")
    w = csv.writer(text)
    w.writerow(["student", "lap", "lap_time_s", "over_reference_pct", "out_of_bounds_fraction",
                "valid"])
    for row in zip(table.student, table.lap, table.lap_time_s, table.out_of_bounds_fraction,
                   table.valid):
        w.writerow([row[0], row[1], f"{row[2]:.3f}", f"{100 * (row[2] / reference_s - 1):.2f}",
                    f"{row[3]:.4f}", row[4]])
    atomic_write_text(directory / "laps.csv", text.getvalue())
    try:
        curve = practice_curve(table)
    except PopulationError:
        curve = None  # too few flying laps to fit (the rest of the summary stands)
    fly = table.flying()
    over = 100 * (fly.lap_time_s / reference_s - 1)
    off = fly.out_of_bounds_fraction > 0
    lines = [
        f"# Population: {cfg.students} students, {cfg.laps} laps, seed {cfg.seed}, coach "
        f"{cfg.coach}",
        "",
        f"Track {cfg.track}, vehicle {cfg.vehicle}. Reference lap {reference_s:.2f} s, "
        f"{reference_name}. Flying laps are laps 1 on (lap 0 starts from rest).",
        "",
        "## Flying laps",
        "",
        f"- {fly.lap.size} laps; over the reference: median {np.median(over):.1f}%, "
        f"10th to 90th percentile {np.percentile(over, 10):.1f} to "
        f"{np.percentile(over, 90):.1f}%, fastest {over.min():.1f}%, slowest {over.max():.1f}%.",
        f"- Laps with two wheels off: {int(off.sum())} ({off.mean():.0%}); time off over all "
        f"flying laps {100 * np.average(fly.out_of_bounds_fraction, weights=fly.lap_time_s):.2f}%.",
        f"- Invalid laps (the car left the simulation): {int((~table.valid).sum())}.",
        "",
        "```",
        *histogram_lines(over),
        "```",
        "",
        "## Practice curve",
        "",
        *(practice_lines(curve) if curve is not None else
          ["Too few flying laps to fit a practice curve (four are needed).", ""]),
        "| flying lap | median lap time, s | over the reference |",
        "| --- | --- | --- |",
        *(f"| {k} | {m:.2f} | {100 * (m / reference_s - 1):+.1f}% |"
          for k, m in zip(*median_per_lap(fly))),
        "",
        "## Instructions",
        "",
        *instruction_lines(read_instructions(logs),
                           [float(table.lap_time_s[(table.student == name) & table.valid].sum())
                            for name in sorted(set(table.student))]),
        "",
        "## Students",
        "",
        "| student | flying laps, s | laps with wheels off |",
        "| --- | --- | --- |",
    ]
    for name in sorted(set(table.student)):
        own = table.student == name
        times = " ".join(f"{t:.1f}" if v and k >= 1 else ("*" if not v else f"({t:.1f})")
                         for k, t, v in zip(table.lap[own], table.lap_time_s[own],
                                            table.valid[own]))
        lines.append(f"| {name} | {times} | "
                     f"{int(np.sum(table.out_of_bounds_fraction[own][table.lap[own] >= 1] > 0))} |")
    lines += ["", "Lap 0 in brackets (standing start); * an invalid lap.", ""]
    if against is not None:
        from study.analysis.instruction_effects import compare, effect_lines
        from tracks.catalog import load_track

        effects = compare(asdict(cfg), directory, against, load_track(cfg.track).length_m)
        lines += effect_lines(effects, against)
        lines += lap_difference_lines(table, read_laps(
            [log_path(against, i) for i in range(cfg.students)]))
    md = directory / "population.md"
    atomic_write_text(md, "\n".join(lines))

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
    ax1.hist(over, bins=np.arange(math.floor(over.min()), math.ceil(over.max()) + 1, 1.0),
             color="tab:blue", edgecolor="white")
    ax1.set_xlabel(f"flying lap, % over the reference ({reference_s:.2f} s)")
    ax1.set_ylabel("laps")
    for name in sorted(set(fly.student)):
        own = fly.student == name
        ax2.plot(fly.lap[own], fly.lap_time_s[own], color="0.7", lw=0.8)
    ax2.plot(*median_per_lap(fly), color="tab:red", lw=2, label="median")
    ax2.set_xlabel("lap")
    ax2.set_ylabel("lap time, s")
    ax2.legend()
    with atomic_output(directory / "laps.png") as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)
    return md, curve
