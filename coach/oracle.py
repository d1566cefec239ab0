"""The oracle teacher: a rule-based instructor that watches a student against the racing line and speaks.

Ten times a second it judges, for every car of a batch, the student's last half second against
the racing line at the same station: lateral offset, speed, and rotation, in the context of the
corner ahead (``tracks.corners``: approach and braking zone, turn-in, exit). Each instruction of
the vocabulary gets a score, about 1 for a clear error:

- ``brake``: faster than the line from the braking point to the apex, or off the brake where the
  line brakes hard and not slower than it;
- ``accelerate``: slower than the line past the apex or on a straight, and not at full throttle;
  or slower than the line and on the brake before the line's braking point (braking early);
- ``stay_left`` / ``stay_right``: right / left of the line by more than a dead band, more so
  where the line matters (from the braking point through the apex);
- ``turn``: at turn-in, turning less than the line does (the curvature of its path, yaw rate
  over speed: a student slower than the line rotates less on the line's own path, and is not
  turning in late for it) while outside the line, still where the line was (one on the line's
  path that turns less is lagging it, not late; one inside it is not late either); or turning
  more than the line while inside it, turned in early. "Turn" is "turn in here", said where the
  line turns in: a student who has not yet turned in takes it as "earlier", one who has as
  "later".

The teacher also keeps a running estimate of each student's habitual errors (the same scores,
averaged over about half a minute). ``gamma`` weighs that skill estimate against the immediate
error, as the paper's semi-synthetic teachers weigh the skill vector against the scenario's label:
0 speaks about what just happened, 1 about what the student usually does wrong (where it applies
now). The most urgent category is spoken when its weighted score clears a bar that the teacher
moves to speak about once every ``interval_s`` on average (lowered while silent, raised after
speaking), and never within ``min_gap_s`` of its last instruction (``coach.speaking``, the rule
the trained coach shares). It says nothing to a car far
off the line or crawling (off the road, recovering), nor to one that slides or is at its limit
(``coach.instructions.Seat``: its driver's hands are full, and a word then costs the most).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dataclasses import dataclass

import numpy as np

from coach.instructions import CATEGORIES, INDEX, Instruction, Judgement, Seat, Teacher
from coach.speaking import SpeakingBar, SpeakingSettings
from tracks.corners import Corners, line_corners

if TYPE_CHECKING:
    from tracks.racing_line import RacingLine

JUDGE_S = 0.5  # the stretch of driving each judgement averages
SPEED_ERROR_MPS = 3.0  # a speed error of this much scores 1
LATERAL_ERROR_M = 1.0  # a lateral error of this much beyond the dead band scores 1
# a lateral error within this is not worth a word (the teacher's speaking bar falls while it is
# silent, and without it the teacher spoke about centimetres: told to move 0.6 m about them,
# the students wove about the line)
LATERAL_DEAD_BAND_M = 0.3
CURVATURE_ERROR_PM = 0.003  # a path curvature short of the line's by this much scores 1
# at turn-in, this far off the line makes a curvature error a turn-in error (outside it and
# turning less: late; inside it and turning more: early)
LATE_OFF_LINE_M = 0.25
LINE_BRAKES_MPS2 = -3.0  # the line brakes hard below this deceleration
APPROACH_S = 1.5  # the approach to a braking point, in time at the student's speed
# "turn" is "turn in here": said from the line's turn-in to this long after it, never before it
# (said up to 0.8 s before it, students who had turned in early heard "turn in here" ahead of
# their own turn-in and turned in earlier still, lap after lap)
TURN_IN_WINDOW_S = (0.0, 0.4)


@dataclass(frozen=True)
class OracleSettings:
    """How the oracle teacher speaks.

    Attributes:
      gamma: weight of the student's habitual errors against the immediate one (0 to 1).
      interval_s: mean interval between instructions it aims for.
      min_gap_s: shortest interval between two instructions.
      decide_hz: how often it considers speaking.
      skill_memory_s: time constant of its running estimate of a student's habitual errors.
      bar_step: how far (log) its speaking bar moves after an instruction; the bar falls by
        the same amount over ``interval_s`` of silence.
      start_bar: the score an instruction needs at first.
      silent_offset_m: it says nothing to a car this far from the racing line (off the road,
        recovering: an instructor does not coach a car in the gravel).
      silent_speed_mps: nor to a car slower than this.
    """

    gamma: float = 0.0
    interval_s: float = 4.0
    min_gap_s: float = 1.5
    decide_hz: float = 10.0
    skill_memory_s: float = 30.0
    bar_step: float = 0.3
    start_bar: float = 1.0
    silent_offset_m: float = 8.0
    silent_speed_mps: float = 8.0

    def validate(self) -> OracleSettings:
        checks = {"gamma": 0.0 <= self.gamma <= 1.0,
                  "decide_hz": 0.5 <= self.decide_hz <= 100.0,
                  "skill_memory_s": self.skill_memory_s > 0.0}
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"oracle settings: {name} = {getattr(self, name)!r} is out of "
                                 "range")
        self.speaking.validate("oracle")
        return self

    @property
    def speaking(self) -> SpeakingSettings:
        """Its speaking rule (``coach.speaking``)."""
        return SpeakingSettings(self.interval_s, self.min_gap_s, self.bar_step, self.start_bar)


class OracleTeacher(Teacher):
    """The rule-based instructor for a batch of students (one per car)."""

    source = "oracle"
    # the sign of every error it judges: the mirror (``coach.controls``) judges them reversed
    error_sign = 1.0

    def __init__(self, line: RacingLine, track_length_m: float, n_cars: int,
                 settings: OracleSettings = OracleSettings()) -> None:
        """``line`` is the racing line (any object with the arrays ``s_m``, ``n_m``, ``vx_mps``,
        ``ax_mps2``, ``r_radps`` and ``kappa_radpm`` along the lap)."""
        self.cfg = settings.validate()
        self.length_m = float(track_length_m)
        self.n = int(n_cars)
        self._s = np.asarray(line.s_m, dtype=float)
        self._n_line = np.asarray(line.n_m, dtype=float)
        self._v_line = np.asarray(line.vx_mps, dtype=float)
        self._ax_line = np.asarray(line.ax_mps2, dtype=float)
        self._r_line = np.asarray(line.r_radps, dtype=float)
        # the line's path curvature as the car drives it (its yaw rate over its speed)
        self._kappa_line = self._r_line / np.maximum(self._v_line, 1.0)
        self.corners: Corners = line_corners(line, self.length_m)
        self._period_s = 1.0 / self.cfg.decide_hz
        self._next_t = -np.inf
        self._samples: list[tuple[float, np.ndarray]] = []  # judged stretch: (t, [fields, cars])
        self._skill = np.zeros((len(CATEGORIES), self.n))
        self._speaking = SpeakingBar(self.n, self.cfg.speaking)
        self._seat = Seat()
        self.spoken: list[Instruction] = []
        # every car's judgement at every decision since ``take_judgements`` was last called
        self._judgements: list[Judgement] = []

    def take_judgements(self) -> list[Judgement]:
        """The judgements made since the last call (``/coach/scores``), and forgets them."""
        out, self._judgements = self._judgements, []
        return out

    def _at(self, values: np.ndarray, s: np.ndarray) -> np.ndarray:
        """The line's ``values`` at stations ``s``, interpolated (where the line's curvature
        ramps in, the nearest station's is off by a good share of the error judged)."""
        return np.interp(s, self._s, values, period=self.length_m)

    def scores(self, stretch: np.ndarray) -> np.ndarray:
        """Immediate scores [categories, cars] of a judged stretch [samples, fields, cars]
        (fields: station, offset, speed, yaw rate, throttle, brake): each error against the
        line at the sample's own station, averaged over the stretch, in the context of the
        latest sample's place on the lap."""
        s_all, n_all, v_all, r_all, throttle, brake = (stretch[:, i] for i in range(6))
        speed_all = np.maximum(v_all, 1.0)
        sign = self.error_sign
        # positive: left of it
        e_n = sign * (n_all - self._at(self._n_line, s_all)).mean(axis=0)
        e_v = sign * (speed_all - self._at(self._v_line, s_all)).mean(axis=0)  # positive: faster
        kappa_line_all = self._at(self._kappa_line, s_all)
        kappa_all = r_all / speed_all
        # turning less than the line (reversed: more), per sample; its other side, turning more
        # (reversed: less), is ``more``
        less = sign * (np.abs(kappa_line_all) - kappa_all * np.sign(kappa_line_all))
        short = np.maximum(less, 0.0).mean(axis=0)
        # how far outside the line: a car that turns in late is still where the line was, on the
        # corner's outside of it (one on the line's path that turns less only lags it; one
        # inside it that turns less keeps away from the edge, and its line is a lateral matter:
        # told "turn" there, students who turned in early and used too little of the road heard
        # "turn in here" before their own turn-in, turned in earlier still, and lost 1.3 s a lap
        # over five laps where they learnt nothing else)
        outside = -np.sign(kappa_line_all) * (n_all - self._at(self._n_line, s_all))
        wide = sign * outside  # its other side, inside the line (reversed: outside), ``inside``
        off_line = np.maximum(wide, 0.0).mean(axis=0)
        # turning more than the line inside it is turning in early (reversed: less, outside,
        # which the oracle calls late: "turn" has no direction of its own, a student takes it
        # from where it hears it against its own turn-in, so the mirror says it as the oracle)
        more = np.maximum(-less, 0.0).mean(axis=0)
        inside = np.maximum(-wide, 0.0).mean(axis=0)
        s, speed = s_all[-1], speed_all[-1]
        c = self.corners
        k = c.section(s)
        to_apex = c.ahead_m(s, c.apex_s_m)
        to_turn_in = c.ahead_m(s, c.turn_in_s_m)
        # the next corner's braking point, seen from the end of this section
        to_next_brake = np.mod(c.brake_s_m[(k + 1) % c.count] - s, self.length_m)
        braking_zone = to_apex >= 0.0
        approach = to_next_brake <= speed * APPROACH_S
        past_apex = to_apex < 0.0
        # off the brake all through a stretch where the line brakes hard all through it
        # (reversed: on the brake all through a stretch where the line does not brake hard)
        line_brakes = self._at(self._ax_line, s_all) < LINE_BRAKES_MPS2
        off_brake = brake < 0.05
        off_where_it_brakes = (line_brakes & off_brake).all(axis=0)
        on_where_it_does_not = (~line_brakes & ~off_brake).all(axis=0)
        idle = off_where_it_brakes if sign > 0 else on_where_it_does_not
        out = np.zeros((len(CATEGORIES), s.size))
        # off the brake where the line brakes hard is braking late only in a car not slower
        # than the line: one that braked early and slowed to its own corner's speed is off
        # the brake there for that, and told "brake" (earlier) it brakes earlier still
        out[INDEX["brake"]] = (braking_zone | approach) * (
            np.maximum(e_v, 0.0) / SPEED_ERROR_MPS
            + 0.5 * idle * (e_v >= 0.0))
        # on the brake, slower than the line, before the line's braking point, where the line is
        # not braking: braking early (reversed: off the brake past the line's braking point,
        # where the line brakes hard). Not on the brake past the line's braking point: a
        # student still braking where the line eases off for the apex brakes for its own
        # slower corner (less grip than the car's), and told "accelerate" there (for it, brake
        # later) it came in faster than its grip (Thunderhill's corner 6, with a long braking
        # zone that the line trails off through, had 23 of the oracle's 49 training offs in
        # mechanism_oracle before this, against 12 uncoached)
        early = (approach & ~braking_zone & on_where_it_does_not if sign > 0
                 else braking_zone & off_where_it_brakes)
        out[INDEX["accelerate"]] = ((past_apex & ~approach) * (throttle.mean(axis=0) < 0.8)
                                    + early) * np.maximum(-e_v, 0.0) / SPEED_ERROR_MPS
        where = np.where(braking_zone, 1.0, 0.5)  # the line matters most into a corner
        out[INDEX["stay_left"]] = where * np.maximum(-e_n - LATERAL_DEAD_BAND_M, 0.0) / \
            LATERAL_ERROR_M
        out[INDEX["stay_right"]] = where * np.maximum(e_n - LATERAL_DEAD_BAND_M, 0.0) / \
            LATERAL_ERROR_M
        before, after = TURN_IN_WINDOW_S
        turning = (to_turn_in <= speed * before) & (to_turn_in >= -speed * after)
        out[INDEX["turn"]] = turning * (np.abs(self._at(self._r_line, s)) > 0.05) * (
            short / CURVATURE_ERROR_PM * np.minimum(off_line / LATE_OFF_LINE_M, 1.0)
            + more / CURVATURE_ERROR_PM * np.minimum(inside / LATE_OFF_LINE_M, 1.0))
        return out

    def watch(self, obs, throttle, brake) -> list[Instruction]:
        """One simulation sample of every car with the pedals applied at it (the ``Teacher``
        contract)."""
        st, pos = obs.state, obs.position
        return self.observe(float(st.t[0]), pos.s, pos.n, st.vx, st.yaw_rate, throttle, brake,
                            st.vy)

    def observe(self, t_s: float, s_m, n_m, vx_mps, yaw_rate_radps, throttle, brake,
                vy_mps=None) -> list[Instruction]:
        """One sample of every car (arrays over cars; s is the lap station; ``vy_mps`` their
        lateral speeds, None: none slides); returns the instructions spoken at this sample (at
        most one per car). It feels the cars' accelerations at its decisions (``Seat``)."""
        sample = np.vstack([np.mod(np.asarray(s_m, dtype=float), self.length_m), n_m, vx_mps,
                            yaw_rate_radps, throttle, brake]).astype(float)
        if sample.shape[1] != self.n:
            raise ValueError(f"oracle: {sample.shape[1]} cars observed, {self.n} expected")
        self._samples.append((float(t_s), sample))
        while self._samples[0][0] < t_s - JUDGE_S:
            self._samples.pop(0)
        if t_s < self._next_t - 1e-9:
            return []
        dt = self._period_s if np.isfinite(self._next_t) else 0.0
        self._next_t = t_s + self._period_s
        now = self.scores(np.stack([x for _, x in self._samples]))
        alpha = dt / self.cfg.skill_memory_s
        self._skill += alpha * (now - self._skill)
        # the habitual error counts where its category applies now
        applies = now > 0.0
        applies[INDEX["stay_left"]] = applies[INDEX["stay_right"]] = True
        g = self.cfg.gamma
        weighted = (1.0 - g) * now + g * self._skill * applies
        best = np.argmax(weighted, axis=0)
        score = weighted[best, np.arange(self.n)]
        # a car off the road or crawling back to it hears nothing (its errors are not ones a
        # line, brake or throttle instruction fixes)
        latest = self._samples[-1][1]
        off_line = np.abs(latest[1] - self._at(self._n_line, latest[0])) > self.cfg.silent_offset_m
        lost = off_line | (latest[2] < self.cfg.silent_speed_mps)
        # nor does a car that slides or is at its limit (``coach.instructions.Seat``)
        lost = lost | self._seat.hands_full(t_s, vx_mps, vy_mps, yaw_rate_radps)
        # the most urgent category, where its score clears the car's bar (``coach.speaking``)
        out = []
        spoke: list[str | None] = [None] * self.n
        for car in self._speaking.speak(t_s, dt, score, lost):
            total = float(weighted[:, car].sum())
            probs = tuple(float(x) for x in weighted[:, car] / total)
            out.append(Instruction(t_s=float(t_s), car=int(car), category=CATEGORIES[best[car]],
                                   source=self.source, probabilities=probs))
            spoke[car] = CATEGORIES[best[car]]
        # its judgement of every car at this decision, spoken or not (``/coach/scores``; what
        # another teacher's words are held against, ``study.analysis.teacher_accuracy``)
        needed = self._speaking.needed
        columns = weighted.T.tolist()
        self._judgements.extend(Judgement(float(t_s), car, tuple(columns[car]),
                                          float(needed[car]), spoke[car])
                                for car in range(self.n))
        self.spoken.extend(out)
        return out


def judge_states(line: RacingLine, track_length_m: float, t_s, s_m, n_m, vx_mps, vy_mps,
                 yaw_rate_radps, throttle, brake,
                 settings: OracleSettings = OracleSettings()) -> OracleTeacher:
    """An oracle fed one recorded car's samples (arrays over samples) in order, as the loop's
    oracle saw them; returns it, its words in ``spoken`` and its judgements still to take."""
    oracle = OracleTeacher(line, track_length_m, 1, settings)
    columns = [np.asarray(c, dtype=float) for c in (t_s, s_m, n_m, vx_mps, yaw_rate_radps,
                                                     throttle, brake, vy_mps)]
    t, s, n, vx, r, th, br, vy = columns
    for i in range(t.size):
        oracle.observe(t[i], s[i:i + 1], n[i:i + 1], vx[i:i + 1], r[i:i + 1], th[i:i + 1],
                       br[i:i + 1], vy[i:i + 1])
    return oracle

