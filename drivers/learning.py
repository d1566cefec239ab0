"""What a student learns from what it perceives: its technique per corner, its own uncertainty about it and its trust in the coach, updated after each lap from its lap time, its offs and what it was told, never from the racing line.

A student's technique is, per corner, one value per dimension of ``TECHNIQUE`` in the units the
dimension names (metres, a share of grip). What it drives on a lap is its technique plus a trial
of its own (exploration: a draw scaled by its uncertainty, so a student that grows sure varies
less). After the lap it knows what it tried, and it perceives:

- its lap time at the line (``Perception.lap_time_s``), against what it expects of itself
  (``Knowledge.baseline_s``, a running mean of its own laps): a faster lap credits every trial
  it made, a slower one debits them, all alike. It cannot tell which corner made the difference,
  so the more it varies at once the noisier each dimension's credit: the problem a coach solves.
  Where a lap timer shows sector times (``Perception.sector_s``, a study's display), each
  sector's time against what it expects of that sector credits the trials of the corners in
  it alone: finer perception, the same rule;
- its offs, per corner, side and part of the corner: a local event whose cause it cannot see.
  The blame is shared among the corner's dimensions by its uncertainty about each, relative to
  the least practice leaves it (the one it is least sure of takes most), each moved toward
  caution (under braking: brake earlier, less grip; once turned in: less grip, turn in later);
- the moments a wheel of its car went over an edge while the car was not sliding (per corner
  and part of it, which side): it saw where it was, so unlike an off's side this one says
  something about its line, and it moves that part of its line away from that edge by its
  uncertainty about it (``edge_step``). A car already sliding when a wheel went over says
  nothing of where it meant to be. It also saw how far the wheel went over, and from then on
  keeps that much more room from that edge through that corner, whatever its technique or a
  coach asks of its line (``Knowledge.edge_room_m``): the room its own precision needs, which
  no instruction about where the line runs tells it;
- its clean passes: familiarity shrinks its uncertainty about a corner, and where it stayed on it
  dares a little more (more grip, a later braking point), which is how an uncoached student gets
  faster until an off pushes it back;
- what it was told (``Heard``): the word names a dimension and a direction, the place it was
  heard names the corner. The student updates its belief about that dimension as being told
  which side its best value lies on by a coach it believes right with probability its trust
  (``told_update``: a sure student moves less, one at even odds not at all), grows surer of it,
  and keeps a consolidated share for good while the rest fades lap by lap. Trust follows how
  the laps with advice went, as the student perceives them (noisily);
- an off where the coach's words had made it bolder (what it still holds of what it was told
  at that corner points away from caution: a later braking point, more grip, an earlier
  turn-in, the throttle sooner): it knows what it changed there and why, so it blames that
  change, takes back what it still holds of it, and counts the off against the coach (a lap a
  unit of credit worse, to its trust). A wrong coach loses its student's trust by the offs it
  causes as well as by the laps; a right one can lose it to an off its advice did not cause.

``learn`` is a pure function of the student's knowledge, its perceptions and its parameters: it
is given neither the racing line, nor the expert, nor the student's hidden best technique, nor
the sign of any error, so no improvement can come from them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

# the technique's dimensions per corner, in the units their names carry; their order is the last
# axis of every [corners, dims] array
# (the lateral position in three parts of the corner: from the braking point to the turn-in, at
# the apex, at the exit; metres left of its own path, which ``drivers.human`` lays out)
TECHNIQUE: tuple[str, ...] = ("brake_late_m", "grip", "turn_early_m", "entry_n_m", "apex_n_m",
                              "exit_n_m", "throttle_late_m")
LATERAL: tuple[str, ...] = ("entry_n_m", "apex_n_m", "exit_n_m")
DIM = {name: i for i, name in enumerate(TECHNIQUE)}
# toward caution, per dimension, by where in the corner it went off (what driving instruction
# teaches of an off): under braking (before its turn-in), an earlier braking point and less
# grip; once turned in (running wide), less grip, a later turn-in and a later throttle. Not its line's side: a
# student that spun under braking into Thunderhill's corner 6 left the road to the left, moved
# its line right, swerved more under braking and spun again, lap after lap (the side of an off
# after a spin says nothing about the line)
CAUTION_ENTRY = np.array([-1.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
CAUTION_EXIT = np.array([0.0, -1.0, -1.0, 0.0, 0.0, 0.0, 1.0])
# where it stayed on, what it dares more of: a later braking point, more grip, the throttle
# sooner
DARE = np.array([1.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0])
# what each word says: the dimension it names and the direction it asks for
MEANING: dict[str, tuple[str, float]] = {
    "brake": ("brake_late_m", -1.0),  # brake earlier
    # get on the power (sooner): the oracle says it past the apex when slower than the line and
    # not at full throttle. Not "more grip": told it about a dozen times a lap, students pushed
    # their grip share to the line's and went off (the line's grip is the car's, not theirs).
    # Heard with its foot on the brake it means brake later (``ON_THE_BRAKE``)
    "accelerate": ("throttle_late_m", -1.0),
    # further left or right at the part of the corner where it was heard (``Heard.part``; the
    # apex where no place is given)
    "stay_left": ("apex_n_m", 1.0),
    "stay_right": ("apex_n_m", -1.0),
    # turn in here: earlier or later by where it was heard against its own turn-in (Heard)
    "turn": ("turn_early_m", 1.0),
}

# what a word means when the student heard it with its foot on the brake (it knows its own feet)
ON_THE_BRAKE: dict[str, tuple[str, float]] = {"accelerate": ("brake_late_m", 1.0)}


@dataclass(frozen=True)
class LearningParams:
    """How one student learns (frozen before any coached run: fitted on uncoached laps only).

    Attributes:
      explore: the spread of its trials, in units of its uncertainty.
      credit_rate: how far a lap's credit moves each trial's dimension, per unit of credit and of
        the trial.
      time_scale_s: a lap this much faster than it expects is one unit of credit.
      baseline_rate: how fast its expectation of its own lap time follows its laps.
      caution_step: how far an off moves the blamed dimensions, in units of their uncertainty.
      edge_step: how far a wheel over an edge moves that part of its line away from the edge,
        in units of its uncertainty about it.
      dare_step: how far a clean pass moves what it dares, in units of its uncertainty.
      familiarity: the share of its uncertainty a clean pass takes away.
      told_step: the size of its response to an instruction against the belief update it
        warrants (1: the update itself, ``hear``).
      consolidated: the share of an instruction's change it keeps for good.
      fade: the share of the rest that is still there after a lap.
      trust_rate: how far one lap with advice moves its trust, per unit of perceived credit.
      perception_sd: the noise on its sense of how a lap went (units of credit).
    """

    explore: float = 0.3
    credit_rate: float = 0.3
    time_scale_s: float = 1.0
    baseline_rate: float = 0.5
    caution_step: float = 1.0
    edge_step: float = 0.5
    dare_step: float = 0.1
    familiarity: float = 0.1
    told_step: float = 1.0
    consolidated: float = 0.5
    fade: float = 0.5
    trust_rate: float = 0.1
    perception_sd: float = 0.5


@dataclass(frozen=True)
class Knowledge:
    """One student's own state of knowledge (arrays [corners, dims] over ``TECHNIQUE``).

    Attributes:
      technique: what it means to do at each corner.
      sd: its uncertainty about each value (the spread of its trials follows it).
      floor_sd: the least uncertainty practice leaves (its consistency).
      explicit: the part of ``technique`` that instructions put there and that is still fading.
      trust: its trust in the coach, 0 to 1.
      baseline_s: the lap time it expects of itself (NaN before its first lap).
      sector_baseline_s: [sectors] the time it expects of each sector of a lap-timer display
        (None until it has seen one).
      edge_room_m: [corners, 2] the room it keeps from the left and the right edge through each
        corner beyond what it started with (None: none yet), from how far its wheels went over.
    """

    technique: np.ndarray
    sd: np.ndarray
    floor_sd: np.ndarray
    explicit: np.ndarray
    trust: float
    baseline_s: float = float("nan")
    sector_baseline_s: np.ndarray | None = None
    edge_room_m: np.ndarray | None = None


@dataclass(frozen=True)
class Heard:
    """One instruction as the student took it: the corner it names (from where it was heard),
    the word, the direction where the word's meaning leaves it to the place (``turn``: turn
    in here, so earlier if heard before its own turn-in and later if after; None: the word's own
    direction, ``MEANING``), whether it was on the brake when it heard it (``ON_THE_BRAKE``:
    "accelerate" while braking is "brake later"), and for a word about its lateral position the
    part of the corner it was heard in (one of ``LATERAL``; None: the word's own)."""

    corner: int
    category: str
    direction: float | None = None
    braking: bool = False
    part: str | None = None

    @property
    def meaning(self) -> tuple[str, float]:
        """The dimension it names and the direction it asks for."""
        name, direction = ON_THE_BRAKE.get(self.category, MEANING[self.category]) \
            if self.braking else MEANING[self.category]
        if self.part is not None and name in LATERAL:
            name = self.part
        return name, direction if self.direction is None else self.direction


@dataclass(frozen=True)
class Perception:
    """What a student perceived of one lap.

    Attributes:
      lap_time_s: its lap time at the line (NaN: the lap was not finished).
      trial: what it tried on the lap, [corners, dims] in the dimensions' units (its own
        choice: it knows it).
      off_side: [corners] the side it left the road at each corner (+1 left, -1 right, 0 none;
        the first off of the corner counts).
      off_exit: [corners] whether that off came once turned in (running wide) rather than under
        braking.
      passed: [corners] the corners it drove through on the lap.
      heard: the instructions it acted on during the lap.
      sector_s: [sectors] the sector times a lap-timer display showed it (None: no display;
        NaN: a lap it does not compare, as its lap time).
      sector_of: [corners] the display's sector each corner lies in (with ``sector_s``).
      edge_side: [corners, parts of ``LATERAL``] the edge a wheel first went over in each part
        of each corner while the car was not sliding (+1 the left, -1 the right, 0 none; None:
        none seen).
      edge_over_m: [corners, 2] the furthest a wheel went over the left and the right edge in
        each corner while the car was not sliding (m; 0: not over; None: none seen).
    """

    lap_time_s: float
    trial: np.ndarray
    off_side: np.ndarray
    passed: np.ndarray
    heard: tuple[Heard, ...] = ()
    off_exit: np.ndarray | None = None
    sector_s: np.ndarray | None = None
    sector_of: np.ndarray | None = None
    edge_side: np.ndarray | None = None
    edge_over_m: np.ndarray | None = None


def explore(knowledge: Knowledge, params: LearningParams, rng: np.random.Generator
            ) -> np.ndarray:
    """The student's trial for its next lap, [corners, dims]: a draw scaled by its uncertainty."""
    return params.explore * knowledge.sd * rng.standard_normal(knowledge.sd.shape)


def told_update(trust: float) -> tuple[float, float]:
    """What being told which side its best value lies on does to a student's normal belief about
    it (mean its technique, spread its uncertainty), from a coach it believes right with
    probability ``trust``: the step of its mean and the factor of its spread, in units of its
    spread. The belief after it is the prior weighted ``trust`` on the side named and
    ``1 - trust`` on the other; its mean moves ``(2 trust - 1) sqrt(2/pi)`` spreads, its variance
    loses ``(2 trust - 1)^2 2/pi`` of itself. Below even odds it ignores the coach (a person who
    distrusts advice does not do its opposite)."""
    sure = max(2.0 * float(trust) - 1.0, 0.0)
    return sure * float(np.sqrt(2.0 / np.pi)), float(np.sqrt(1.0 - sure * sure * 2.0 / np.pi))


def hear(knowledge: Knowledge, heard: Heard, params: LearningParams,
         trust: float | None = None) -> Knowledge:
    """An instruction acted on: the dimension and direction its word names, at the corner where
    it was heard, updated as being told which side its best value lies on (``told_update``: by
    its uncertainty and its trust in the coach, or ``trust`` where given: 1 for a sign it knows
    for certain); it grows surer there."""
    name, direction = heard.meaning
    k, d = heard.corner, DIM[name]
    technique, explicit, sd = (a.copy() for a in (knowledge.technique, knowledge.explicit,
                                                   knowledge.sd))
    step_sd, narrowed = told_update(knowledge.trust if trust is None else trust)
    step = direction * params.told_step * step_sd * sd[k, d]
    technique[k, d] += step
    explicit[k, d] += step
    sd[k, d] = max(sd[k, d] * narrowed, knowledge.floor_sd[k, d])
    return replace(knowledge, technique=technique, explicit=explicit, sd=sd)


def learn(knowledge: Knowledge, seen: Perception, params: LearningParams,
          rng: np.random.Generator) -> Knowledge:
    """The student's knowledge after a lap, from what it perceived of it (see the module
    docstring); ``rng`` draws the noise on its sense of how the lap went."""
    technique, sd = knowledge.technique.copy(), knowledge.sd.copy()
    floor = knowledge.floor_sd
    baseline, trust = knowledge.baseline_s, knowledge.trust
    finished = np.isfinite(seen.lap_time_s)
    credit = 0.0
    sectors = knowledge.sector_baseline_s
    shown = seen.sector_s is not None and finished
    if finished and np.isfinite(baseline):
        credit = float(np.clip((baseline - seen.lap_time_s) / params.time_scale_s, -2.0, 2.0))
        if not shown:
            # every trial credited alike: it cannot tell which corner made the lap
            technique += params.credit_rate * credit * seen.trial
    if shown:
        now = np.asarray(seen.sector_s, dtype=float)
        if sectors is not None and np.all(np.isfinite(sectors)):
            # each sector's time credits the trials of its own corners
            per = np.clip((sectors - now) / params.time_scale_s, -2.0, 2.0)
            technique += params.credit_rate * per[np.asarray(seen.sector_of)][:, None] * \
                seen.trial
            sectors = sectors + params.baseline_rate * (now - sectors)
        else:
            sectors = now.copy()
    off = seen.off_side != 0
    # an off: blame shared by uncertainty over the corner's dimensions, toward caution
    exit_ = np.zeros(off.shape, bool) if seen.off_exit is None else np.asarray(seen.off_exit)
    caution = np.where(exit_[:, None], CAUTION_EXIT, CAUTION_ENTRY)
    # its uncertainty about each dimension relative to the least practice leaves it (the
    # dimensions' units differ: metres, shares of grip)
    unsure = (sd / np.maximum(floor, 1e-12)) ** 2 * (caution != 0)
    share = unsure / np.maximum(unsure.sum(axis=1, keepdims=True), 1e-12)
    technique += np.where(off[:, None], params.caution_step * caution * sd * share, 0.0)
    # an off where what it was told had made it bolder: that change is taken back
    bolder = off[:, None] & (caution * knowledge.explicit < 0.0)
    technique -= np.where(bolder, knowledge.explicit, 0.0)
    blamed = int(bolder.any(axis=1).sum())
    if seen.edge_side is not None:
        # a wheel over an edge where it saw itself: that part of its line moves away from it
        lateral = [DIM[name] for name in LATERAL]
        technique[:, lateral] -= params.edge_step * np.asarray(seen.edge_side, dtype=float) * \
            sd[:, lateral]
    room = knowledge.edge_room_m
    if seen.edge_over_m is not None:
        # and it keeps as much more room from that edge there as its wheel went over by
        room = np.asarray(seen.edge_over_m, dtype=float) + (0.0 if room is None else room)
    # a clean pass: surer of the corner, and daring a little more there
    clean = seen.passed & ~off
    technique += np.where(clean[:, None], params.dare_step * DARE * sd, 0.0)
    sd = np.where(clean[:, None], np.maximum(sd * (1.0 - params.familiarity), floor), sd)
    # what it was told: a consolidated share stays, the rest fades
    explicit = np.where(bolder, 0.0, knowledge.explicit)
    leaving = explicit * (1.0 - params.fade)
    technique -= leaving * (1.0 - params.consolidated)
    explicit = explicit - leaving
    timed = bool(seen.heard) and finished and np.isfinite(baseline)
    if timed or blamed:
        # each off it blames on advice counts as a lap a unit of credit worse
        sensed = (credit if timed else 0.0) - blamed + \
            params.perception_sd * float(rng.standard_normal())
        trust = float(np.clip(trust + params.trust_rate * np.tanh(sensed), 0.0, 1.0))
    if finished:
        baseline = seen.lap_time_s if not np.isfinite(baseline) else \
            baseline + params.baseline_rate * (seen.lap_time_s - baseline)
    return replace(knowledge, technique=technique, sd=sd, explicit=explicit, trust=trust,
                   baseline_s=baseline, sector_baseline_s=sectors, edge_room_m=room)
