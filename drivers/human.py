"""Human-proxy drivers: students with human limits who drive the simulator's car, hear a coach and learn over laps.

Each car of a batch is one student with its own ``DriverProfile``. What it means to do at each
corner is its technique (``drivers.learning``: braking point, grip share, turn-in, lateral
position at the entry, the apex and the exit, throttle point, each in its own units, with its own
uncertainty about each); what it drives on a
lap is that plus a trial of its own. From the technique it plans the line it intends (the racing
line's shape, closer to the middle of the road by its own share, turned in earlier or later by its
turn-in, moved sideways by its lateral positions at each corner's entry, apex and exit,
changing lanes on the straights), the speed it
dares (its grip share of the line's cornering grip on its own line's curvature, slowing mostly
before it turns in, braking at its own braking point and no harder than its tyres leave it in a
bend, accelerating from its own throttle point as the car does at full pedal at its own speed).
How it gets the car there is a preview controller of the road ahead, as driver models since
MacAdam's optimal preview control are: the expert's NMPC machinery (``drivers.expert``) tracking
the student's own line and speed over its 1.8 s preview, re-planned ten times a second (a
person's rate, not a computer's), from what the student saw a reaction time ago carried forward
by its own expectation. Its hands and feet lag the plan (first-order lags) and are noisy
(Ornstein-Uhlenbeck motor noise on the steering and the pedals).

Novices start with the habits driving instruction describes: they brake early, turn in early and
get on the throttle late (by their own spread, always that side), keep away from the edges, and
now and then mean to enter a corner too fast. What a student learns after each lap it learns from
what it perceived (``drivers.learning.learn``): its own lap time at the line, its offs (where,
which side, under braking or once turned in), where a wheel went over an edge while it was not
sliding (which part of which corner, which side, how far), the corners it drove cleanly, what it
tried and what it was told. How far its wheels went over an edge in a corner it keeps as room
from that edge there from then on, whatever it is told of its line (``_limits``). It is never
given the racing line's times, the expert, the sign of an error or its own hidden best
technique.

An instruction it hears (``coach.instructions``) is acted on after a latency, with a probability
(compliance): the word names a dimension of its technique and a direction, the place names the
corner (``drivers.learning.hear``); the change is a belief update, by its uncertainty and its
trust in the coach, a fast explicit part that fades lap by lap and a consolidated share that
stays. It drives the new way from just ahead of the car (its line and speed ease into it over
the way it covers in ``CHANGE_AHEAD_S``, no faster there than it dares on the line it then
drives; in the braking zone of the corner the word is about, it drives that corner as it
began it and the new way from its apex on); no pedal or steering is overridden. Hearing a word
costs a moment's attention, whatever was said: while the word holds the central stage its view of the
car waits (``ATTENTION_DELAY_S``). The student does not know whether it is coached: any effect of
coaching comes out of this mechanism alone.

Planning (intended line and speed target along the lap) is vectorised over the batch; the motor
program plans one car at a time, on one compiled solver shared by the batch.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.ndimage import maximum_filter1d, uniform_filter1d

from coach.instructions import Instruction, Student, category_index, sliding
from drivers.corner_weights import (EXIT_AFTER_APEX_M, LANE_CHANGE_S, ease, lane_change_weight,
                                    lateral_weights, turn_in_weight)
from drivers.expert import ExpertDriver, ExpertSettings
from drivers.learning import (DIM, LATERAL, TECHNIQUE, Heard, Knowledge, LearningParams, Perception,
                              explore, learn)
from drivers.learning import hear as heed
from drivers.ocp_vehicle import OcpVehicle
from drivers.profiles import DriverProfile, ProfileError
from drivers.speed_passes import gather, slow_down
from drivers.student_records import LapOutcome, Memory, Pending
from sim.cars import Controls
from sim.driver import Observation
from tracks.corners import Corners, line_corners
from tracks.geometry import Track
from tracks.racing_line import RacingLine
from vehicles.params import VehicleParams

CORNERING_MPS2 = 3.0  # the line's lateral acceleration above which a station is cornering
BLEND_M = 25.0  # the grip the line finds at a station is its peak over this distance
EDGE_KEEP_M = 0.3  # the intended line keeps this far inside the edge (beyond half the car)
# a student's lateral bias toward an edge saturates smoothly as its line nears that edge (the
# edge is there to see: it drives up to it, never past it). Clipped at the edge instead, a
# biased line bent where it met the edge and where it left it, kinks that its own speed plan
# then slowed for: an intermediate's biases of a few decimetres cost it seconds a lap, several
# times what missing an apex by as much costs on the geometry of a corner
# and each of its positions is no nearer an edge than the road leaves there: the racing line
# touches the outside edge at the turn-in and the exit and the inside at the apex, so a position
# toward that edge is taken at that place (the least room within KEY_ROOM_M of it), before the
# positions are blended along the corner. Saturated only station by station, a bias toward an
# edge the line touches at the apex bent its line where the room shut and where it opened
# again, by half the line's own curvature at Thunderhill's corners 0 and 8 (an intermediate, the
# profile, at 0863fc5, 0.36 to 0.48 m toward the inside), and it planned 19 to 23 % under the
# line's apex speed there
KEY_ROOM_M = 10.0
CURVATURE_SMOOTH_M = 10.0  # a line's curvature is judged over this length
GRIP_FLOOR = 0.5
RECOVERING_M = 1.5  # this far off its own line, a student is getting back to it, not placing it
# each word heard costs attention, whatever it says: the psychological refractory period
# measured in simulated driving (Levy, Pashler and Boer, Psychological Science 17(3), 2006),
# brake reactions 174 ms slower with a concurrent auditory task at the same moment than 350 ms
# apart, which the authors explain by the central bottleneck: what the driver sees while the
# word takes the central stage waits for it. So for this long after the word's onset the
# student's view stays what it saw as the word came (stale by the time since, the most a
# bottleneck of this length leaves), then catches up. Held stale by the full 174 ms for 350 ms
# instead (four times the cost), the view lagged in the moments the oracle speaks about, the car
# in trouble: in the mechanism study at 600fbf5 (its report's table of offs and the words before
# them) the ablation's coached students went off 73 times in training, 49 of them within a
# second after a word (a quarter of training lies there), against 43 offs told nothing
ATTENTION_DELAY_S = 0.174
# a novice's habits, as driving instruction describes them: it brakes early and turns in early
# (by its own spread, always that side), and now and then enters a corner too fast (a share of
# its corners at this much more grip than it means to use: how offs happen)
FAST_ENTRY_SHARE = 0.1
FAST_ENTRY_GRIP = 0.04
UNSURE_GRIP = 0.02  # its uncertainty about grip beyond the gap to its own ceiling
FLOOR_SHARE = 0.25  # practice leaves this share of its first uncertainty
BRAKE_APPROACH_M = 60.0  # a braking-point error reaches this far before the line's braking point
PLAN_PERIOD_S = 0.1  # a student re-plans ten times a second
ON_BRAKE = 0.02  # its foot is on the brake above this pedal
# what it acts on eases into its line and speed over the way it covers in this long ahead (as
# deliberately as it changes lanes), at least this far. Eased over 30 m whatever its speed, a
# 0.2 m move of its line at 40 m/s bent its path by 1.8 m/s^2 more than its speed plan allowed
# for, enough to run a corner's limit wide: in the mechanism study at 600fbf5, 30 of the 89
# training offs under the random teacher came 1 to 2 s after a word (a student acts on one 0.5
# to 0.8 s after it), 13 in the first second
CHANGE_AHEAD_S = LANE_CHANGE_S
CHANGE_AHEAD_M = 30.0
# each re-plan runs the expert's solver iterations: with two or three (real-time iteration) a
# sampled student's laps came out within 0.5 s and a plan cost 2.35 or 3.40 ms instead of 5.45,
# but a student told stay_left moved its line 0.13 or 0.18 m in the 6 s after instead of more
# than 0.2 (tests/drivers/test_human.py): the motor program followed its own changed line less


def _arrays(profiles: list[DriverProfile]) -> dict[str, np.ndarray]:
    return {f.name: np.array([getattr(p, f.name) for p in profiles], dtype=float)
            for f in dataclasses.fields(DriverProfile) if f.name != "name"}


class HumanDriver(Student):
    """A batch of human-proxy students (one per car), with their memories, hearing and learning.

    ``act`` drives; ``hear`` passes spoken instructions; ``outcomes`` and ``memory`` say what they
    did and learned.
    """

    name = "human"

    def __init__(self, track: Track, line: RacingLine, params: VehicleParams,
                 profiles: list[DriverProfile], seed: int = 0, control_dt_s: float = 0.02,
                 planner: ExpertDriver | None = None,
                 student_ids: list[int] | None = None, knows_signs: bool = False,
                 sector_times: int = 0) -> None:
        """``line`` is the racing line; ``knows_signs`` makes them the ablation's students,
        handed the sign of their errors (``know``) so that nothing a coach says is news to them;
        ``sector_times`` the sectors of a lap-timer display they see (equal lengths of the lap
        from the line; 0: the lap time alone); ``planner`` an
        expert planning every ``PLAN_PERIOD_S`` whose compiled solver the students share (built,
        or loaded from the cache, when not given); ``student_ids`` each student's number in its
        population (its random streams come from ``(seed, id)``; by default its place in this
        batch), so that a population split over processes drives as it would in one batch."""
        if not profiles:
            raise ProfileError("a human-proxy batch needs at least one profile")
        self.profiles = [p.validate() for p in profiles]
        self.knows_signs = bool(knows_signs)
        self.track, self.line, self.params = track, line, params
        self.n = len(profiles)
        self.dt = control_dt_s
        self.p = _arrays(self.profiles)
        self.corners: Corners = line_corners(line, track.length_m)
        self._s = np.asarray(line.s_m, dtype=float)
        self._ds = float(track.length_m / self._s.size)
        self._section = self.corners.section(self._s)
        self._n_line = np.asarray(line.n_m, dtype=float)
        self._v_line = np.asarray(line.vx_mps, dtype=float)
        lateral = self._v_line ** 2 * np.abs(np.asarray(line.kappa_radpm, dtype=float))
        self._cornering = lateral > CORNERING_MPS2
        # the grip the line finds at each station (its peak nearby: the line eases off the
        # limit where it straightens, the road's grip does not)
        reach = max(1, int(round(BLEND_M / (track.length_m / lateral.size))))
        wrapped = np.concatenate([lateral[-reach:], lateral, lateral[:reach]])
        self._lateral_line = np.lib.stride_tricks.sliding_window_view(
            wrapped, 2 * reach + 1).max(axis=1)
        self._kappa_track = track.curvature(self._s)
        # its car as its speed passes know it (the planner's friction, the racing line's)
        self._car = OcpVehicle.from_params(params)
        self._mu_scale = ExpertSettings().grip_scale
        self._grade, self._bend = np.moveaxis(track.road_profile(self._s), -1, 0)
        self._sideslip_line = np.arctan2(np.asarray(line.vy_mps), self._v_line)
        wl, wr = track.widths(self._s)
        keep = params.chassis.width_m / 2 + EDGE_KEEP_M
        self._n_lo, self._n_hi = -(wr - keep), wl - keep
        # how far its contact patches reach to either side of its centre (a wheel over an edge)
        self._half_track_m = max(params.chassis.track_front_m, params.chassis.track_rear_m) / 2
        # the room a student keeps from an edge ramps in and out over the way a line change takes
        self._room_ramp = 2 * int(round(CHANGE_AHEAD_M / (track.length_m / self._s.size))) + 1
        self._line_section_s = np.bincount(self._section, weights=self._ds / self._v_line,
                                           minlength=self.corners.count)
        # where in each section the braking zone is (from the braking point to the apex)
        to_apex = self.corners.ahead_m(self._s, self.corners.apex_s_m)
        self._braking_zone = to_apex >= 0.0
        self._past_apex_m = np.where(self._braking_zone, np.inf, -to_apex)  # inf: not past it
        # the corner each station's braking is for: its own from the braking point to the apex,
        # the next one over the approach to that one's braking point (-1: none)
        nxt = (self._section + 1) % self.corners.count
        to_next = np.mod(self.corners.brake_s_m[nxt] - self._s, track.length_m)
        self._braking_for = np.where(to_next <= BRAKE_APPROACH_M, nxt,
                                     np.where(self._braking_zone, self._section, -1))
        where = (self.corners, self._s, self._section, track.length_m)
        self._turn_weight = turn_in_weight(*where)
        self._lane_weight = lane_change_weight(*where, self._v_line)
        self._apex_weight, self._exit_weight = lateral_weights(*where)
        # where each position is taken: the turn-in, the apex, the exit (as ``lateral_weights``
        # places it), each with the stations within KEY_ROOM_M
        c = self.corners
        to_next = np.mod(np.roll(c.brake_s_m, -1) - c.apex_s_m, track.length_m)
        exit_s = c.apex_s_m + np.minimum(0.5 * to_next, EXIT_AFTER_APEX_M)
        reach = max(1, int(round(KEY_ROOM_M / self._ds)))
        self._key = [np.mod(np.round(np.mod(k_s, track.length_m) / self._ds).astype(int)[:, None]
                            + np.arange(-reach, reach + 1)[None, :], self._s.size)
                     for k_s in (c.turn_in_s_m, c.apex_s_m, exit_s)]
        self._turning_zone = (self.corners.ahead_m(self._s, self.corners.turn_in_s_m) <= 5.0) & \
            self._braking_zone
        self.max_steer_rad = params.steering.max_angle_rad
        # one random stream per student and purpose: a student drives the same whatever batch it
        # is in, and hearing an instruction draws nothing from its motor noise
        ids = list(range(self.n)) if student_ids is None else [int(i) for i in student_ids]
        if len(ids) != self.n:
            raise ValueError(f"{len(ids)} student ids for {self.n} profiles")
        self._noise_rng = [np.random.default_rng([seed, i, 0]) for i in ids]
        self._hear_rng = [np.random.default_rng([seed, i, 1]) for i in ids]
        self._lap_rng = [np.random.default_rng([seed, i, 2]) for i in ids]
        k = self.corners.count
        # personal errors per corner, within two spreads (a 4-sigma bias is not a style)
        # what each student knows (drivers.learning), from its habits; what it drives each lap
        # is that plus its own trial
        draws = np.clip(np.array([r.standard_normal((6, k)) for r in self._lap_rng]), -2, 2)
        fast = np.array([r.uniform(size=k) < FAST_ENTRY_SHARE for r in self._lap_rng])
        p = self.p
        technique = np.stack([
            -np.abs(draws[:, 0]) * p["brake_point_sd_m"][:, None],  # early braking
            p["grip_fraction"][:, None] + fast * FAST_ENTRY_GRIP,
            np.abs(draws[:, 1]) * p["turn_in_sd_m"][:, None],  # early turn-in
            draws[:, 2] * p["line_bias_sd_m"][:, None],  # its lateral position: entry,
            draws[:, 4] * p["line_bias_sd_m"][:, None],  # apex
            draws[:, 5] * p["line_bias_sd_m"][:, None],  # and exit
            np.abs(draws[:, 3]) * p["throttle_late_sd_m"][:, None]],  # late throttle
            axis=2)  # [cars, corners, dims]
        sd = np.repeat(np.stack([p["brake_point_sd_m"],
                                 p["grip_ceiling"] - p["grip_fraction"] + UNSURE_GRIP,
                                 p["turn_in_sd_m"], p["line_bias_sd_m"], p["line_bias_sd_m"],
                                 p["line_bias_sd_m"], p["throttle_late_sd_m"]],
                                axis=1)[:, None],
                       k, axis=1)
        self.params = [LearningParams(familiarity=float(p["learning_rate"][i]),
                                      told_step=float(p["instruction_gain"][i]),
                                      consolidated=float(p["retention"][i]))
                       for i in range(self.n)]
        self.knowledge = [Knowledge(technique=technique[i], sd=sd[i],
                                    floor_sd=FLOOR_SHARE * sd[i],
                                    explicit=np.zeros_like(sd[i]), trust=float(p["compliance"][i]))
                          for i in range(self.n)]
        self._tried = np.array([explore(self.knowledge[i], self.params[i], self._lap_rng[i])
                                for i in range(self.n)])
        self.memory = Memory(*(np.zeros((self.n, k)) for _ in range(len(TECHNIQUE))))
        for car in range(self.n):
            self._drive_as_known(car)
        # the motor program: one preview controller per student on one compiled solver
        first = planner if planner is not None else ExpertDriver(
            track, line, params, ExpertSettings(plan_period_s=PLAN_PERIOD_S))
        self._planners = [first.clone() for _ in range(self.n)]
        self._plan_all()
        self._delay = np.maximum(np.round(self.p["reaction_s"] / self.dt).astype(int), 1)
        self._seen: list[Observation] = []
        self._steer = np.zeros(self.n)
        self._throttle = np.zeros(self.n)
        self._brake = np.zeros(self.n)
        self._noise = np.zeros((3, self.n))
        self._noise_block = None
        self._noise_at = 0
        self._pending: list[Pending] = []
        self._heard_at = np.full(self.n, -np.inf)  # the onset of the last word each heard
        self._extra = int(round(ATTENTION_DELAY_S / self.dt))
        self._lap = None
        self._lap_start_s = np.zeros(self.n)  # its own clock at the line
        self._lap_time = np.zeros((self.n, k))
        self._lap_off = np.zeros((self.n, k))
        self._lap_off_side = np.zeros((self.n, k))
        self._lap_off_exit = np.zeros((self.n, k), dtype=bool)
        self._lap_edge = np.zeros((self.n, k, len(LATERAL)))  # Perception.edge_side
        self._lap_over = np.zeros((self.n, k, 2))  # Perception.edge_over_m
        self._edge_live = np.zeros(self.n, dtype=bool)  # a wheel over since it went over gripping
        self._wheels_off_before = np.zeros(self.n, dtype=int)  # at the sample before
        self._lap_heard = np.zeros((self.n, k))
        self._lap_told: list[list[Heard]] = [[] for _ in range(self.n)]
        if sector_times < 0 or sector_times != int(sector_times):
            raise ValueError(f"sector_times {sector_times!r}: a count of sectors, 0 for none")
        self.sector_times = int(sector_times)
        # the display's timing lines split the lap into equal lengths; a corner is in the sector
        # of its braking point, where most of what it does there begins (Thunderhill's last
        # corner brakes before the line and has its apex after it)
        self._sector_m = track.length_m / max(self.sector_times, 1)
        self._sector_of = np.minimum((self.corners.brake_s_m // self._sector_m).astype(int),
                                     max(self.sector_times, 1) - 1)
        self._lap_sector_s = np.zeros((self.n, max(self.sector_times, 1)))
        self.outcomes: list[LapOutcome] = []
        self.heard: list[Instruction] = []
        self.acted: list[tuple[float, int, str]] = []

    # ------------------------------------------------------------------ planning
    def _plan_all(self) -> None:
        self._intended = np.zeros((self.n, self._s.size))
        self._v_target = np.zeros((self.n, self._s.size))
        self._plan(np.arange(self.n))

    def _path_curvature(self, n_m: np.ndarray) -> np.ndarray:
        """Curvature [cars, stations] of lines given by their offsets ``n_m`` at the stations,
        smoothed over a few metres (a line is driven, not its station-to-station wiggle)."""
        xy = self.track.to_xy(self._s[None, :], n_m)
        d1 = (np.roll(xy, -1, axis=1) - np.roll(xy, 1, axis=1)) / (2 * self._ds)
        d2 = (np.roll(xy, -1, axis=1) - 2 * xy + np.roll(xy, 1, axis=1)) / self._ds ** 2
        k = (d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]) / \
            np.maximum(np.hypot(d1[..., 0], d1[..., 1]), 1e-6) ** 3
        return self._smooth(k, CURVATURE_SMOOTH_M)

    def _smooth(self, rows: np.ndarray, length_m: float) -> np.ndarray:
        """Moving average of rows [cars, stations] over ``length_m`` round the closed lap."""
        width = max(1, int(round(length_m / self._ds)))
        kernel = np.ones(width) / width
        pad = np.concatenate([rows[:, -width:], rows, rows[:, :width]], axis=1)
        return np.array([np.convolve(r, kernel, mode="same") for r in pad])[:, width:-width]

    @staticmethod
    def _within_room(position_m: np.ndarray, hi: np.ndarray, lo: np.ndarray,
                     where: np.ndarray) -> np.ndarray:
        """Positions [cars, corners] toward an edge no nearer it than the room on that side
        (``hi`` left, ``lo`` right, [cars, stations]) leaves at stations ``where`` [corners, k]:
        about the position with room to spare, the room without."""
        room = np.maximum(np.where(position_m >= 0.0, hi[:, where].min(axis=2),
                                   lo[:, where].min(axis=2)), 1e-3)
        return room * np.tanh(position_m / room)

    def _rows(self, cars: np.ndarray) -> Memory:
        """The memory of students ``cars`` (copies of their rows)."""
        return Memory(**{name: getattr(self.memory, name)[cars].copy() for name in TECHNIQUE})

    def _line(self, cars: np.ndarray) -> np.ndarray:
        """The line [cars, stations] students ``cars`` intend from their memory: the racing
        line's shape by their share of the road, turned in by their turn-in, moved sideways by
        their lateral positions."""
        sec = self._section
        m = self.memory
        use = self.p["track_use"][cars][:, None]
        base = self._n_line * use
        # its turn-in: in a braking zone its line is the one ``turn_early_m`` further on
        early = self.memory.turn_early_m[cars][:, sec] * self._turn_weight
        at = np.mod(self._s[None, :] + early, self.track.length_m)
        base = np.array([np.interp(a, self._s, b, period=self.track.length_m)
                         for a, b in zip(at, base)])
        n_lo, n_hi = self._limits(cars)
        hi, lo = n_hi - base, base - n_lo  # the room on either side
        entry, apex, out = (self._within_room(getattr(m, name)[cars], hi, lo, self._key[j])
                            for j, name in enumerate(("entry_n_m", "apex_n_m", "exit_n_m")))
        nxt = (sec + 1) % self.corners.count
        entry_here, apex, out = entry[:, sec], apex[:, sec], out[:, sec]
        bias = entry_here + self._apex_weight * (apex - entry_here) + \
            self._exit_weight * (out - apex) + self._lane_weight * (entry[:, nxt] - out)
        room = np.maximum(np.where(bias >= 0.0, hi, lo), 1e-3)
        bias = room * np.tanh(bias / room)  # about the bias with room to spare, the edge without
        return np.clip(base + bias, n_lo, n_hi)

    def _limits(self, cars: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The nearest to the right and the left edge [cars, stations] the lines of students
        ``cars`` come: ``EDGE_KEEP_M`` inside them, and the room each learned to keep through each
        corner (``Knowledge.edge_room_m``), eased in and out about the corner's ends."""
        k = self.corners.count
        room = np.stack([np.zeros((k, 2)) if self.knowledge[c].edge_room_m is None
                         else self.knowledge[c].edge_room_m for c in cars])[:, self._section]
        room = uniform_filter1d(maximum_filter1d(room, self._room_ramp, axis=1, mode="wrap"),
                                self._room_ramp, axis=1, mode="wrap")
        n_lo, n_hi = self._n_lo + room[..., 1], self._n_hi - room[..., 0]
        mid = 0.5 * (n_lo + n_hi)  # a road narrower than both rooms: its middle
        return np.minimum(n_lo, mid), np.maximum(n_hi, mid)

    def _cap(self, cars: np.ndarray, n_m: np.ndarray, grip: np.ndarray,
             curvature: np.ndarray) -> np.ndarray:
        """The speed [cars, stations] students ``cars`` dare on lines ``n_m`` (of ``curvature``)
        at their grip shares ``grip`` [cars, stations] where they corner, no faster than the
        racing line."""
        # as fast as the grip it dares holds on its own path: the share of the lateral
        # acceleration the racing line uses there, on its own line's curvature
        cap = np.sqrt(grip * self._lateral_line / np.maximum(np.abs(curvature), 1e-4))
        cap = np.where(self._cornering, cap, np.inf)
        # slow in: from turn-in to the apex no faster than a share SLOW_IN of the way from
        # the line's speed down to its apex speed (a student's brakes are mostly off before the
        # wheel goes in; in this car, whose rear brakes lock first, trail braking at the limit
        # turns a slide into a spin)
        apex = self.corners.apex_speed_mps[self._section]
        early = (apex + (1.0 - self.p["slow_in"][cars][:, None]) * (self._v_line - apex)) \
            * np.sqrt(grip)
        cap = np.where(self._turning_zone, np.minimum(cap, early), cap)
        # never faster than the racing line anywhere (on a straight the line's speed is the
        # car's own acceleration from the corner before: a student gets there no sooner)
        return np.minimum(cap, self._v_line)

    def _gather(self, w_cap: np.ndarray, curvature: np.ndarray, grip: np.ndarray,
                waiting: np.ndarray) -> np.ndarray:
        """``drivers.speed_passes.gather`` on its own car and road, at grip shares ``grip``."""
        return gather(self._car, w_cap, curvature, self._mu_scale * grip, self._grade,
                      self._bend, waiting, self._ds)

    def _slow_down(self, cars: np.ndarray, v_mps: np.ndarray, curvature: np.ndarray,
                   grip: np.ndarray) -> np.ndarray:
        """``drivers.speed_passes.slow_down`` at each one's deceleration and grip ``grip``."""
        return slow_down(self._car, v_mps, curvature, self._mu_scale * grip,
                         self.p["brake_decel_mps2"][cars][:, None], self._bend, self._ds)

    def _speed(self, cars: np.ndarray, n_m: np.ndarray, m: Memory) -> np.ndarray:
        """The speed target [cars, stations] of students ``cars`` on lines ``n_m`` by the
        technique ``m`` (rows over ``cars``): its grip, braking and throttle points."""
        sec = self._section
        grip = m.grip[:, sec]
        curvature = np.abs(self._path_curvature(n_m))
        v = self._cap(cars, n_m, grip, curvature)
        # its throttle point: it holds its speed from the apex until ``throttle_late_m`` past
        # it before it accelerates
        waiting = self._past_apex_m[None, :] < m.throttle_late_m[:, sec]
        w = self._gather(v * v, curvature, grip, waiting)
        v = self._slow_down(cars, np.sqrt(w), curvature, grip)
        # its braking-point error: in a braking zone it aims for the speed of a station
        # ``brake_late_m`` behind it (late: faster than its own curve)
        late = m.brake_late_m[:, self._braking_for] * (self._braking_for >= 0)
        shifted = np.mod(self._s[None, :] - late, self.track.length_m)
        idx = np.clip(np.round(shifted / self._ds).astype(int), 0, self._s.size - 1)
        # braking late, it comes to its turn-in faster than it meant to (it brakes harder at the
        # end, or runs wide), but where it corners it means no more than its own curve: the
        # grip it dares, slowing for what is ahead at the deceleration it dares. Shifted all the
        # way to the apex, a braking point 6 m late put a novice 1.8 m/s over its own grip
        # through the middle of Thunderhill's corner 6 (255 m from its braking point to its
        # apex), where students told "accelerate" on the brake (brake later) ran wide and off
        v_late = np.take_along_axis(v, idx, axis=1)
        return np.where(self._cornering[None, :], np.minimum(v_late, v), v_late)

    def _plan(self, cars: np.ndarray, from_s_m: np.ndarray | None = None,
              before: Memory | None = None, hold_m: np.ndarray | None = None) -> None:
        """Each student's intended line and speed target along the lap from its memory. With
        ``from_s_m`` (each car's station) the change eases in ahead of the car over the way it
        covers in ``CHANGE_AHEAD_S``: its line and speed do not jump where it is, and on the way
        it is no faster than it dares on the line it drives there (the bend of the change
        itself included); ``before`` is its memory before the change (its grip then);
        ``hold_m`` (per car, metres ahead of it) keeps the old plan that far, the change
        easing in from there."""
        if cars.size == 0:
            return
        line = self._line(cars)
        now = self._rows(cars)
        v = self._speed(cars, line, now)
        if from_s_m is None:
            self._intended[cars], self._v_target[cars] = line, v
        else:
            old_n, old_v = self._intended[cars], self._v_target[cars]
            at = np.mod(np.round(np.asarray(from_s_m) / self._ds).astype(int), self._s.size)
            ease_m = np.maximum(CHANGE_AHEAD_S * old_v[np.arange(cars.size), at], CHANGE_AHEAD_M)
            ahead = np.mod(self._s[None, :] - np.asarray(from_s_m)[:, None], self.track.length_m)
            held = np.zeros(cars.size) if hold_m is None else np.asarray(hold_m, dtype=float)
            w = ease((ahead - held[:, None]) / ease_m[:, None])
            n = old_n + w * (line - old_n)
            was = now if before is None else before
            grip = np.maximum(was.grip, now.grip)[:, self._section]
            # what the line it will drive allows, over what its old line allowed: where the
            # old plan was faster than its own line allowed (its own late braking), that stays
            k_new, k_old = (np.abs(self._path_curvature(a)) for a in (n, old_n))
            room = self._slow_down(cars, self._cap(cars, n, grip, k_new), k_new, grip)
            own = np.maximum(old_v - self._slow_down(cars, self._cap(cars, old_n, grip, k_old),
                                                     k_old, grip), 0.0)
            self._intended[cars] = n
            self._v_target[cars] = np.where(w > 0.0, np.minimum(old_v + w * (v - old_v),
                                                                room + own), old_v)
        curvature = self._path_curvature(self._intended[cars])
        # what its preview controller tracks: its line, the heading along it (less the racing
        # line's sideslip: the body points off the path by that), its speed, its rotation
        n = self._intended[cars]
        dn = (np.roll(n, -1, axis=1) - np.roll(n, 1, axis=1)) / (2 * self._ds)
        path_xi = np.arctan2(dn, 1.0 - n * self._kappa_track)
        for j, car in enumerate(cars):
            self._planners[car].follow(n[j], path_xi[j] - self._sideslip_line,
                                       self._v_target[car], curvature[j])

    # ------------------------------------------------------------------ hearing
    def hear(self, instructions: list[Instruction]) -> None:
        """Instructions spoken to the students; each is acted on after the student's latency,
        if it complies."""
        for ins in instructions:
            category_index(ins.category)
            if not 0 <= ins.car < self.n:
                raise ValueError(f"instruction for car {ins.car}, batch of {self.n}")
            self.heard.append(ins)
            # hearing a word costs attention whatever it says and whatever is done with it
            self._heard_at[ins.car] = ins.t_s
            if self.knows_signs:
                # it knows what the coach would say (``know``): what it hears tells it nothing
                # (nor does it believe a coach that says otherwise)
                continue
            if self._hear_rng[ins.car].uniform() < self.p["compliance"][ins.car]:
                t = ins.t_s + self.p["instruction_latency_s"][ins.car]
                where = float(self._seen[-1].position.s[ins.car]) if self._seen else np.nan
                self._pending.append(Pending(t, ins.car, ins.category, where,
                                             bool(self._brake[ins.car] > ON_BRAKE)))

    def know(self, judgements: list[Instruction]) -> None:
        """The ablation (``knows_signs``): what a coach would say, handed to the students as
        knowledge of their own errors' signs, taken at once and for certain (the belief update
        of a sign known for sure, ``drivers.learning.told_update(1)``), at no cost of attention
        and whatever the coach heard says. Students that know this have nothing to learn from
        a coach: the ablation shows that a coach's effect is its information."""
        if not self.knows_signs:
            raise ValueError("know: these students are not the ablation's (knows_signs)")
        if not self._seen:
            return
        pos = self._seen[-1].position
        for ins in judgements:
            if not 0 <= ins.car < self.n:
                raise ValueError(f"judgement for car {ins.car}, batch of {self.n}")
            car = ins.car
            self._act_on(car, ins.category, float(pos.s[car]), ins.t_s, float(pos.s[car]),
                         float(pos.n[car]), bool(self._brake[car] > ON_BRAKE), known=True)

    def _drive_as_known(self, car: int) -> None:
        """What student ``car`` drives: its technique plus its trial, within what a car allows
        (a grip share beyond its own ceiling only as a trial or a misjudged entry)."""
        driven = self.knowledge[car].technique + self._tried[car]
        for name in TECHNIQUE:
            getattr(self.memory, name)[car] = driven[:, DIM[name]]
        self.memory.grip[car] = np.clip(self.memory.grip[car], GRIP_FLOOR, 1.05)

    def _station(self, s_m: float) -> int:
        """The index of the station at or before ``s_m`` on the lap."""
        return int(np.mod(s_m, self.track.length_m) / self._ds) % self._s.size

    def _past_own_turn_in_m(self, car, corner, s_m):
        """How far station ``s_m`` lies past the student's own turn-in point of ``corner`` (its
        technique, which it knows; negative before it, within half a lap)."""
        own = self.corners.turn_in_s_m[corner] - self.memory.turn_early_m[car, corner]
        half = self.track.length_m / 2
        return np.mod(np.asarray(s_m) - own + half, self.track.length_m) - half

    def _is_past_apex(self, s_m: float) -> bool:
        """Whether station ``s_m`` lies past the apex of its section's corner."""
        return float(self.corners.ahead_m(np.array([s_m]), self.corners.apex_s_m)[0]) < 0.0

    def _lateral_part(self, car: int, k_now: int, s_m: float, past_apex: bool
                      ) -> tuple[int, str]:
        """The corner and the part of its line (one of ``LATERAL``) that station ``s_m`` of
        section ``k_now`` belongs to for student ``car``: the corner's entry before its own
        turn-in, its apex from there, its exit once past the apex, and past the exit the next
        corner's entry (the straight that sets it up)."""
        turned = self._past_own_turn_in_m(car, k_now, s_m) >= 0.0
        out = past_apex and self._exit_weight[self._station(s_m)] >= 1.0
        part = "entry_n_m" if out or not turned else "exit_n_m" if past_apex else "apex_n_m"
        return ((k_now + 1) % self.corners.count if out else k_now), part

    def _act_on(self, car: int, category: str, s_m: float, t_s: float,
                heard_s_m: float | None = None, n_m: float | None = None,
                braking: bool = False, known: bool = False) -> None:
        """Student ``car`` acts on an instruction at station ``s_m`` and offset ``n_m``, heard
        at ``heard_s_m`` with its foot on the brake or not: the word names a dimension of its
        technique and a direction, where it is names the corner (``drivers.learning.hear``). It
        attention it cost was paid when it was heard; ``known``: a sign it knows (``know``),
        for certain."""
        if category in ("stay_left", "stay_right") and n_m is not None:
            # far off its own line it is busy getting back to it (off the road, or sliding):
            # where it is then says nothing about where its line should go
            i = self._station(s_m)
            if abs(n_m - self._intended[car, i]) > RECOVERING_M:
                return
        where = s_m if heard_s_m is None or not np.isfinite(heard_s_m) else heard_s_m
        k_now = int(self.corners.section(np.array([s_m]))[0])
        past_apex = self._is_past_apex(s_m)
        # the corner an instruction is about: this one until its apex, then the next (except
        # accelerate, which is about getting out of this one)
        k = (k_now + 1) % self.corners.count if past_apex and category != "accelerate" else k_now
        if braking:
            # on the brake it is about the corner it is braking for
            i = self._station(where)
            k = int(self._braking_for[i]) if self._braking_for[i] >= 0 else k
        direction, part = None, None
        if category in ("stay_left", "stay_right"):
            k, part = self._lateral_part(car, k_now, where, past_apex)
        if category == "turn":
            # "turn" is "turn in here": later than it does if it heard it past its own turn-in
            # point (its technique, which it knows), earlier if before it
            direction = -1.0 if self._past_own_turn_in_m(car, k, where) > 0.0 else 1.0
        told = Heard(k, category, direction, braking, part)
        before = self._rows(np.array([car]))
        self.knowledge[car] = heed(self.knowledge[car], told, self.params[car],
                                   1.0 if known else None)
        if not known:  # what it knows is not advice: its trust does not follow it
            self._lap_told[car].append(told)
            self._lap_heard[car, k_now] += 1
            self.acted.append((t_s, car, category))
        self._drive_as_known(car)
        # driven the new way from just ahead of the car (its line and speed ease into it);
        # but in the braking zone of the corner it is about, it is committed to that corner as
        # it began it: what it changes there it does from the apex on, and the next time
        # round. Moved at once, a student braking into Thunderhill's corner 3 and told
        # stay_left moved its line inside while braking at its limit: in the mechanism study at
        # 91a4c11, 22 of 121 such words were followed by an off to the outside 0.5 to 2.5 s
        # later, against 7 of 84 where the students had the words and did nothing with them
        # (the ablation). Held only while its foot was still on the brake (0d1dced), 15 of 107
        # still were: a novice is off the brake before it acts on a word heard braking (its
        # latency, 0.8 s), and then turns in on the line it was told
        hold = None
        if k == k_now and not past_apex:
            hold = np.array([np.mod(self.corners.apex_s_m[k] - s_m, self.track.length_m)])
        self._plan(np.array([car]), np.array([s_m]), before, hold)

    # ------------------------------------------------------------------ learning
    def _learn(self, car: int, lap: int, lap_time_s: float) -> None:
        """After a lap: what the student perceived of it (its lap time at the line, NaN for a
        lap from rest, which it does not compare; its offs per corner and side; the corners it
        drove; what it acted on) updates what it knows (``drivers.learning.learn``), and it
        chooses its trial for the next lap."""
        lost = self._lap_time[car] - self._line_section_s  # for the analyses, not the student
        off = self._lap_off[car]
        self.outcomes.append(LapOutcome(car, lap, lost, off.copy(), self._lap_heard[car].copy()))
        seen = Perception(lap_time_s=lap_time_s, trial=self._tried[car],
                          off_side=self._lap_off_side[car].copy(),
                          passed=self._lap_time[car] > 0.0, heard=tuple(self._lap_told[car]),
                          off_exit=self._lap_off_exit[car].copy(),
                          sector_s=self._lap_sector_s[car].copy() if self.sector_times else None,
                          sector_of=self._sector_of if self.sector_times else None,
                          edge_side=self._lap_edge[car].copy(),
                          edge_over_m=self._lap_over[car].copy())
        rng = self._lap_rng[car]
        self.knowledge[car] = learn(self.knowledge[car], seen, self.params[car], rng)
        self._tried[car] = explore(self.knowledge[car], self.params[car], rng)
        self._drive_as_known(car)
        self._lap_time[car] = 0.0
        self._lap_sector_s[car] = 0.0
        self._lap_off[car] = 0.0
        self._lap_off_side[car] = 0.0
        self._lap_off_exit[car] = False
        self._lap_edge[car] = 0.0
        self._lap_over[car] = 0.0
        self._lap_heard[car] = 0.0
        self._lap_told[car] = []
        self._plan(np.array([car]))

    # ------------------------------------------------------------------ driving
    def _motor_noise(self) -> np.ndarray:
        """Ornstein-Uhlenbeck noise [3, cars] (steer, throttle, brake), stationary spread as
        the profiles say, drawn in blocks per student."""
        if self._noise_block is None or self._noise_at >= self._noise_block.shape[1]:
            self._noise_block = np.stack([r.standard_normal((500, 3)) for r in self._noise_rng],
                                         axis=2).transpose(1, 0, 2)  # [3, 500, cars]
            self._noise_at = 0
        w = self._noise_block[:, self._noise_at]
        self._noise_at += 1
        a = self.dt / self.p["noise_tau_s"]
        scale = np.vstack([self.p["steer_noise_rad"], self.p["pedal_noise"], self.p["pedal_noise"]])
        self._noise += -a * self._noise + np.sqrt(2 * a) * scale * w
        return self._noise

    def _sees(self, car: int, t_s: float) -> tuple[Observation, float]:
        """What student ``car`` saw a reaction time ago (stamped now), and how long ago: its
        motor program carries that on by its own model of the car (``ExpertDriver.predicted``),
        wrong by whatever its hands, feet and the road did meanwhile."""
        # while a word it heard holds the central stage, its view waits: it is what it was as
        # the word came (``ATTENTION_DELAY_S``)
        since = t_s - self._heard_at[car]
        busy = int(round(since / self.dt)) if 0.0 <= since < ATTENTION_DELAY_S - 1e-9 else 0
        back = min(int(self._delay[car]) + busy, len(self._seen) - 1)
        obs = self._seen[-1 - back]
        # its own car's row of every field (a copy: the motor program may keep it)
        rows = slice(car, car + 1)
        st = type(obs.state)(**{name: value[rows].copy() for name, value in
                                vars(obs.state).items()})
        pos = type(obs.position)(**{name: value[rows].copy() for name, value in
                                    vars(obs.position).items()})
        lag = back * self.dt
        st.t = np.full(1, t_s)
        # the gear and revs it hears now (its feet work on the car as it is)
        now = self._seen[-1].state
        st.gear, st.engine_rpm = now.gear[car:car + 1].copy(), now.engine_rpm[car:car + 1].copy()
        return Observation(st, pos), lag

    def _see_edges(self, s_m, sec_now, n_m, wheels_off, vx_mps, vy_mps) -> None:
        """What the students see of the road's edges at one sample (arrays over cars, ``sec_now``
        their sections): a wheel going over an edge from a car fully on the road and not sliding,
        the first in each part of each corner of the lap, by its side (``Perception.edge_side``).
        A car rejoining from the grass crosses an edge too, but that says where it went off, which
        its off already told it, not where its line runs close."""
        # a sliding car (``coach.instructions.SLIDING_RAD``) is out of its driver's hands: where
        # a wheel of it goes over the edge then says nothing about the line it meant
        gripping = ~sliding(vx_mps, vy_mps)
        edge = (wheels_off >= 1) & (self._wheels_off_before == 0) & gripping
        self._wheels_off_before = np.asarray(wheels_off).copy()
        # how far over it went, seen while the car still grips (its whole side over is an off)
        self._edge_live = (self._edge_live | edge) & (np.asarray(wheels_off) >= 1)
        live = np.flatnonzero(self._edge_live & gripping)
        if live.size:
            n = np.asarray(n_m, dtype=float)[live]
            left = n >= 0.0
            wl, wr = self.track.widths(np.asarray(s_m, dtype=float)[live])
            over = np.minimum(np.abs(n) + self._half_track_m - np.where(left, wl, wr),
                              self._half_track_m)
            at = (live, np.asarray(sec_now)[live].astype(int), np.where(left, 0, 1))
            self._lap_over[at] = np.maximum(self._lap_over[at], over)
        for car in np.flatnonzero(edge):
            s = float(s_m[car])
            k_now = int(sec_now[car])
            past_apex = self._is_past_apex(s)
            k, part = self._lateral_part(int(car), k_now, s, past_apex)
            j = LATERAL.index(part)
            if self._lap_edge[car, k, j] == 0.0:
                self._lap_edge[car, k, j] = 1.0 if n_m[car] >= 0.0 else -1.0

    def act(self, obs: Observation) -> Controls:
        st, pos = obs.state, obs.position
        t = float(st.t[0])
        self._seen.append(obs)
        if len(self._seen) > int(self._delay.max()) + self._extra + 1:
            self._seen.pop(0)
        if self._lap is None:
            self._lap = pos.lap.copy()
            self._lap_start_s[:] = t
        # what it perceives of the lap under way, per corner: where it is, its offs and their
        # side (the road's edges and its own car, no more)
        sec_now = self.corners.section(pos.s)
        cars = np.arange(self.n)
        self._lap_time[cars, sec_now] += self.dt
        if self.sector_times:
            shown = np.minimum((pos.s // self._sector_m).astype(int), self.sector_times - 1)
            self._lap_sector_s[cars, shown] += self.dt
        off = pos.wheels_off >= 2
        self._lap_off[cars, sec_now] += off
        first = off & (self._lap_off_side[cars, sec_now] == 0)
        if np.any(first):
            self._lap_off_side[cars[first], sec_now[first]] = np.where(pos.n[first] >= 0, 1.0,
                                                                       -1.0)
            # once turned in: past its own turn-in point (its technique, which it knows)
            c, k = cars[first], sec_now[first]
            self._lap_off_exit[c, k] = self._past_own_turn_in_m(c, k, pos.s[first]) >= 0.0
        self._see_edges(pos.s, sec_now, pos.n, pos.wheels_off, st.vx, st.vy)
        for car in np.flatnonzero(pos.lap > self._lap):
            lap = int(self._lap[car])
            # its own lap time at the line; a lap from rest it does not compare with the others
            lap_s = t - self._lap_start_s[car] if lap > 0 else float("nan")
            self._lap_start_s[car] = t
            self._learn(int(car), lap, lap_s)
        self._lap = pos.lap.copy()
        due = [q for q in self._pending if q.t_s <= t + 1e-9]
        self._pending = [q for q in self._pending if q.t_s > t + 1e-9]
        for q in due:
            self._act_on(q.car, q.category, float(pos.s[q.car]), t, q.heard_s_m,
                         float(pos.n[q.car]), q.braking)

        steer_cmd = np.zeros(self.n)
        throttle_cmd = np.zeros(self.n)
        brake_cmd = np.zeros(self.n)
        for car, planner in enumerate(self._planners):
            if planner.replans_at(t):  # what it saw matters only when it plans again
                seen, lag = self._sees(car, t)
                state = planner.predicted(seen, lag) if lag > 0.0 and planner.has_plan else None
                u = planner.act(seen, state)
            else:
                u = planner.held_controls
            steer_cmd[car], throttle_cmd[car], brake_cmd[car] = \
                u.steer_rad[0], u.throttle[0], u.brake[0]
        noise = self._motor_noise()
        a_s = np.minimum(self.dt / self.p["steer_lag_s"], 1.0)
        a_p = np.minimum(self.dt / self.p["pedal_lag_s"], 1.0)
        self._steer += a_s * (steer_cmd - self._steer)
        self._throttle += a_p * (throttle_cmd - self._throttle)
        self._brake += a_p * (brake_cmd - self._brake)
        steer = np.clip(self._steer + noise[0], -self.max_steer_rad, self.max_steer_rad)
        # a foot off a pedal does not tremble on it; one foot: on the brake, off the throttle
        on_brake = self._brake > ON_BRAKE
        throttle = np.where(on_brake | (self._throttle < 0.01), 0.0,
                            np.clip(self._throttle + noise[1], 0.0, 1.0))
        brake = np.where(on_brake, np.clip(self._brake + noise[2], 0.0, 1.0), 0.0)
        return Controls(steer, throttle, brake)

    @property
    def planner_stats(self):
        """The motor programs' solve statistics, one per student."""
        return [p.stats for p in self._planners]
