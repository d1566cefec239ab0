"""The browser viewer of session logs (viser): the track in 3D, the car replayed along a lap, a ghost, the coach's instructions and telemetry by distance.

``trackcoach view LOG.mcap [LOG2.mcap ...]`` serves one page. The scene is the terrain under the
track (the heightfield's construction on a coarser grid), the road between its edges, the start
and finish line, the racing line the log carries, the LC500 built from the same primitives as its
MJCF visual shell (front wheels steered by the logged road-wheel angle) and a trail behind it
coloured by speed. A second car, translucent, is the ghost: another log's lap (or another lap of
the same log) placed where it was at the same distance along the lap. The coach's instructions in
the lap are markers on the track where each was spoken, a caption while it is fresh, and a table.
Telemetry charts share the distance axis and a dot that follows the replay: speed, pedals,
steering, the time delta to the reference (the ghost's lap, or the racing line's plan without a
ghost), and a g-g diagram.

The server listens on 127.0.0.1 unless told otherwise. It serves viser's own client files and
the logs named on the command line, read once here; nothing on the page names or opens a file.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import viser

from study.review.config import ViewerConfig
from study.review.meshes import (car_parts, polyline_segments, road_mesh, speed_colours,
                                 terrain_mesh)
from study.review.replay import (GRAVITY_MPS2, Lap, ReplayError, Session, describe, load_session,
                                 metadata_json, quaternion_zyx, reference_clock, time_delta)
from vehicles import DEFAULT_VEHICLE
from vehicles.params import ParameterError, VehicleParams, load_vehicle

SPEEDS = ("0.25x", "0.5x", "1x", "2x", "4x", "8x")
NO_GHOST = "no ghost"
# beside the car at the same distance (the lines compared), or where it was at the same time
# into its lap (the gap seen as a distance)
GHOST_PLACEMENT = ("at the same distance", "at the same time")
CATEGORY_RGB = {"brake": (220, 40, 40), "accelerate": (40, 170, 60), "stay_left": (40, 110, 230),
                "stay_right": (240, 150, 20), "turn": (150, 60, 200)}
ROAD_RGB = (92, 92, 98)
TERRAIN_RGB = (96, 138, 70)
GHOST_RGB = (150, 190, 255)
LINE_RGB = (255, 0, 200)
KMH_PER_MPS = 3.6


def _vehicle(session: Session) -> VehicleParams:
    try:
        return load_vehicle(session.metadata.get("vehicle", DEFAULT_VEHICLE))
    except ParameterError:
        # a log of a vehicle file that is not at hand: draw the bundled coupe
        return load_vehicle(DEFAULT_VEHICLE)


def _span(series: tuple[np.ndarray, ...]) -> tuple[float, float]:
    """A y range holding every finite value of the series, with a margin."""
    values = np.concatenate([np.asarray(v, float).ravel() for v in series])
    values = values[np.isfinite(values)]
    if not len(values):
        return (-1.0, 1.0)
    lo, hi = float(values.min()), float(values.max())
    pad = 0.06 * (hi - lo) if hi > lo else 1.0
    return (lo - pad, hi + pad)


class Viewer:
    """A viser server replaying the logs it was given."""

    def __init__(self, paths: list[Path], config: ViewerConfig = ViewerConfig(),
                 first: Session | None = None, ghost_in_background: bool = True) -> None:
        """``first`` is the first log's session if it was already read; the second log, the
        ghost at start, is read after the page is ready when ``ghost_in_background``."""
        if not paths:
            raise ReplayError("view: give at least one log")
        self.config = config
        self.paths = list(paths)
        self._names = [self._name(i) for i in range(len(self.paths))]
        self._sessions: dict[int, Session] = {} if first is None else {0: first}
        self._lock = threading.RLock()
        started = time.perf_counter()
        self.main = self._session(0)
        self.server = viser.ViserServer(host=config.host, port=config.port, verbose=False,
                                        label="trackcoach")
        self.server.scene.set_up_direction("+z")
        self.server.gui.configure_theme(control_width="large", show_share_button=False,
                                        dark_mode=False)
        self._parts, self._wheel_centres = car_parts(_vehicle(self.main))
        self._track_handles: list = []
        self._marker_handles: list = []
        self._lap: Lap = self.main.fastest_lap()
        self._ghost: Session | None = None
        self._ghost_lap: Lap | None = None
        self._reference = None
        self._last_chart = 0.0
        self._playing = False
        self._draw_track(self.main)
        self._car = self._add_car("/car", None, 1.0)
        self._ghost_car = self._add_car("/ghost", GHOST_RGB, 0.45)
        self._ghost_car[0].visible = False
        self._build_gui()
        self._select_lap(self._lap)
        self.server.on_client_connect(self._on_connect)
        self.open_s = time.perf_counter() - started
        self._thread = threading.Thread(target=self._play_loop, daemon=True)
        self._thread.start()
        self.ghost_ready = threading.Event()
        if len(self.paths) > 1 and ghost_in_background:
            threading.Thread(target=self._first_ghost, daemon=True).start()
        elif len(self.paths) > 1:
            self._first_ghost()
        else:
            self.ghost_ready.set()

    def _first_ghost(self) -> None:
        """The second log races as the ghost (read here, after the page is up)."""
        try:
            self._session(1)
            if self._ghost_log.value == NO_GHOST:
                self._ghost_log.value = self._names[1]  # runs _select_ghost
        except ReplayError as error:
            self._ghost_note.content = f"Ghost not loaded: {error}"
        finally:
            self.ghost_ready.set()

    # ---- data -----------------------------------------------------------------------------

    def _name(self, index: int) -> str:
        name = self.paths[index].name
        # two logs of the same name from different folders stay apart
        if sum(p.name == name for p in self.paths) > 1:
            name = f"{self.paths[index].parent.name}/{name}"
        return name

    def _session(self, index: int) -> Session:
        with self._lock:
            if index not in self._sessions:
                self._sessions[index] = load_session(self.paths[index])
            return self._sessions[index]

    @property
    def url(self) -> str:
        host = self.config.host
        shown = f"[{host}]" if ":" in host else host
        if host in ("0.0.0.0", "::"):
            shown = "127.0.0.1"
        return f"http://{shown}:{self.server.get_port()}"

    # ---- scene ----------------------------------------------------------------------------

    def _draw_track(self, session: Session) -> None:
        scene = self.server.scene
        for handle in self._track_handles:
            handle.remove()
        cfg = self.config
        terrain_v, terrain_f = terrain_mesh(session, cfg.terrain_cell_m)
        road_v, road_f, left, right = road_mesh(session)
        h = [scene.add_mesh_simple("/track/terrain", terrain_v, terrain_f, color=TERRAIN_RGB,
                                   flat_shading=False, cast_shadow=False),
             scene.add_mesh_simple("/track/road", road_v, road_f, color=ROAD_RGB,
                                   side="double", cast_shadow=False)]
        edges = np.concatenate([polyline_segments(left + [0, 0, 0.03], True),
                                polyline_segments(right + [0, 0, 0.03], True)])
        h.append(scene.add_line_segments("/track/edges", edges, (245, 245, 245), thickness=2.0,
                                         thickness_units="screen"))
        track = session.track
        a, b = track.edges(np.array([0.0]))
        z0 = float(track.elevation(np.array([0.0]))[0]) + 0.2
        finish = np.array([[[*a[0], z0], [*b[0], z0]]], dtype=np.float32)
        h.append(scene.add_line_segments("/track/finish", finish, (255, 255, 255),
                                         thickness=6.0, thickness_units="screen"))
        h.append(scene.add_label("/track/finish/label", "start / finish",
                                 position=(float(a[0][0]), float(a[0][1]), z0 + 2.0)))
        line = session.raceline
        if line is not None:
            z = track.elevation(line.s_m) + 0.2
            pts = np.column_stack([line.x_m, line.y_m, z])
            h.append(scene.add_line_segments("/track/raceline", polyline_segments(pts, True),
                                             LINE_RGB, thickness=2.0, thickness_units="screen"))
        for number, (_, apex, _) in enumerate(track.corners(), start=1):
            p = track.position(np.array([apex]))[0]
            zc = float(track.elevation(np.array([apex]))[0]) + 4.0
            h.append(scene.add_label(f"/track/corner_{number}", f"T{number}",
                                     position=(float(p[0]), float(p[1]), zc)))
        self._track_handles = h
        centre = np.array([track.x_m.mean(), track.y_m.mean(), track.z_m.mean()])
        span = float(max(np.ptp(track.x_m), np.ptp(track.y_m)))
        self._overview = (centre + np.array([0.0, -0.6 * span, 0.55 * span]), centre)
        cam = self.server.initial_camera
        cam.position, cam.look_at = self._overview
        cam.far = 20.0 * span
        cam.near = 0.5

    def _add_car(self, name: str, colour, opacity: float):
        scene = self.server.scene
        root = scene.add_frame(name, show_axes=False)
        wheels = [scene.add_frame(f"{name}/wheel_{k}", show_axes=False,
                                  position=tuple(self._wheel_centres[k])) for k in range(4)]
        for i, part in enumerate(self._parts):
            parent = name if part.wheel is None else f"{name}/wheel_{part.wheel}"
            scene.add_mesh_simple(f"{parent}/part_{i}", part.vertices, part.faces,
                                  color=part.rgb if colour is None else colour,
                                  opacity=None if opacity >= 1.0 else opacity,
                                  cast_shadow=False)
        label = scene.add_label(f"{name}/caption", "", position=(0.0, 0.0, 2.2),
                                anchor="bottom-center", font_screen_scale=1.3)
        label.visible = False
        return root, wheels, label

    def _draw_markers(self) -> None:
        scene = self.server.scene
        for handle in self._marker_handles:
            handle.remove()
        handles = []
        s, ins = self.main.states, self.main.instructions
        for n, i in enumerate(self.main.instructions_in(self._lap)):
            row = int(ins.row[i])
            category, source = str(ins.category[i]), str(ins.source[i])
            at = (float(s["x"][row]), float(s["y"][row]), float(s["z"][row]) + 1.6)
            handles.append(scene.add_icosphere(f"/coach/marker_{n}", radius=0.7,
                                               color=CATEGORY_RGB.get(category, (0, 0, 0)),
                                               position=at, cast_shadow=False))
            t_lap = float(ins.t_s[i] - self._lap.start_t_s)
            # sized in the scene, so far markers shrink instead of crowding the horizon
            handles.append(scene.add_label(f"/coach/marker_{n}/label",
                                           f"{category} ({source}) {t_lap:.1f} s",
                                           position=(0.0, 0.0, 1.0), font_size_mode="scene",
                                           font_scene_height=0.9, anchor="bottom-center"))
        self._marker_handles = handles

    # ---- gui ------------------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.add_markdown("**trackcoach** replay")
        with gui.add_folder("Replay"):
            self._log = gui.add_dropdown("Log", self._names, initial_value=self._names[0])
            self._laps = gui.add_dropdown("Lap", self._lap_labels(self.main),
                                          initial_value=self._lap.label())
            # no icon: viser reads its icon archive on first use, 0.2 s of the open time
            self._play = gui.add_button("Play")
            self._speed = gui.add_dropdown("Speed", SPEEDS, initial_value="1x")
            self._time = gui.add_slider("Time in lap, s", min=0.0,
                                        max=max(float(self._lap.lap_time_s), 0.1), step=0.02,
                                        initial_value=0.0)
            self._follow = gui.add_checkbox("Follow the car", initial_value=True)
            self._readout = gui.add_markdown("")
        with gui.add_folder("Ghost"):
            self._ghost_log = gui.add_dropdown("Ghost log", (NO_GHOST, *self._names),
                                               initial_value=NO_GHOST)
            self._ghost_laps = gui.add_dropdown("Ghost lap", ("fastest",),
                                                initial_value="fastest")
            self._ghost_by = gui.add_dropdown("Ghost placed", GHOST_PLACEMENT,
                                              initial_value=GHOST_PLACEMENT[0])
            self._ghost_note = gui.add_markdown("No ghost: the time delta is to the racing "
                                                "line's plan.")
        with gui.add_folder("Coach"):
            self._caption = gui.add_markdown("")
            self._coach_table = gui.add_markdown("")
        with gui.add_folder("Telemetry"):
            self._charts = self._add_charts()
        with gui.add_folder("Session", expand_by_default=False):
            self._about = gui.add_markdown(self._about_text())
        self._log.on_update(lambda _: self._select_log(self._names.index(self._log.value)))
        self._laps.on_update(lambda _: self._select_lap_label(self._laps.value))
        self._play.on_click(lambda _: self._toggle())
        self._time.on_update(lambda _: self._show(self._time.value))
        self._ghost_log.on_update(lambda _: self._select_ghost())
        self._ghost_laps.on_update(lambda _: self._select_ghost())
        self._ghost_by.on_update(lambda _: self._show(self._time.value))
        self._follow.on_update(lambda _: self._camera_follow_changed())

    def _add_charts(self) -> dict:
        gui = self.server.gui
        empty = np.zeros(2)
        dot = {"label": "now", "stroke": "#000000", "width": 0, "auto": False,
               "points": {"show": True, "size": 9, "fill": "#000000"}}
        scales = {"x": {"time": False}}

        def chart(title, series):
            data = tuple(empty for _ in range(len(series) + 1))
            return gui.add_uplot(data, ({"label": "distance, m"}, *series), title=title,
                                 scales=scales, aspect=2.2)

        return {
            "speed": chart("speed, km/h", ({"label": "car", "stroke": "#d62728", "width": 1.5},
                                           {"label": "reference", "stroke": "#1f77b4",
                                            "width": 1.0}, dot)),
            "pedals": chart("throttle and brake, %",
                            ({"label": "throttle", "stroke": "#2ca02c", "width": 1.5},
                             {"label": "brake", "stroke": "#d62728", "width": 1.5}, dot)),
            "steer": chart("road-wheel angle, deg",
                           ({"label": "car", "stroke": "#9467bd", "width": 1.5},
                            {"label": "reference", "stroke": "#1f77b4", "width": 1.0}, dot)),
            "delta": chart("time delta to the reference, s (+ behind)",
                           ({"label": "delta", "stroke": "#ff7f0e", "width": 1.5}, dot)),
            "gg": gui.add_uplot(
                (empty, empty, empty, empty, empty),
                ({"label": "lateral, g"},
                 {"label": "samples", "stroke": "#d62728", "width": 0,
                  "points": {"show": True, "size": 3, "fill": "#d62728"}},
                 {"label": "1 g", "stroke": "#999999", "width": 1.0},
                 {"label": "1 g, braking side", "stroke": "#999999", "width": 1.0}, dot),
                title="g-g diagram: longitudinal g against lateral g",
                scales={"x": {"time": False}}, aspect=1.2),
        }

    def _about_text(self) -> str:
        return f"{describe(self.main)}\n\n```\n{metadata_json(self.main)}\n```"

    def _lap_labels(self, session: Session) -> tuple[str, ...]:
        return tuple(lp.label() for lp in self._drawable_laps(session))

    @staticmethod
    def _drawable_laps(session: Session) -> list[Lap]:
        return [lp for lp in session.laps if lp.end_row - lp.first_row >= 25]

    # ---- selection ------------------------------------------------------------------------

    def _select_log(self, index: int) -> None:
        with self._lock:
            self._playing = False
            self._play.label = "Play"
            old_track = self.main.track
            self.main = self._session(index)
            if self.main.track.name != old_track.name or \
                    self.main.track.length_m != old_track.length_m:
                self._draw_track(self.main)
            self._about.content = self._about_text()
            lap = self.main.fastest_lap()
            self._laps.options = self._lap_labels(self.main)
            self._laps.value = lap.label()
            self._select_lap(lap)
            self._select_ghost()

    def _select_lap_label(self, label: str) -> None:
        for lap in self._drawable_laps(self.main):
            if lap.label() == label:
                self._select_lap(lap)
                return

    def _select_lap(self, lap: Lap) -> None:
        with self._lock:
            speed = self.main.states["speed"]
            # the trail's colour scale: this log's speeds, so laps of one log compare
            lo, hi = float(np.nanpercentile(speed, 1)), float(np.nanpercentile(speed, 99))
            self._speed_span = (lo, max(hi, lo + 1.0))
            self._lap = lap
            self._telemetry = self.main.telemetry(lap, self.config.telemetry_ds_m)
            self._time.max = max(float(self.main.lap_clock(lap)[-1]), 0.1)
            self._draw_markers()
            self._coach_table.content = self._instruction_table()
            self._update_reference()
            if self._time.value != 0.0:
                self._time.value = 0.0  # runs _show
            else:
                self._show(0.0)

    def _select_ghost(self) -> None:
        with self._lock:
            name = self._ghost_log.value
            if name == NO_GHOST:
                self._ghost, self._ghost_lap = None, None
                self._ghost_laps.options = ("fastest",)
            else:
                ghost = self._session(self._names.index(name))
                labels = ("fastest", *self._lap_labels(ghost))
                if tuple(self._ghost_laps.options) != labels:
                    self._ghost_laps.options = labels
                chosen = self._ghost_laps.value
                lap = ghost.fastest_lap()
                for candidate in self._drawable_laps(ghost):
                    if candidate.label() == chosen:
                        lap = candidate
                if ghost.track.name != self.main.track.name:
                    self._ghost_note.content = (f"{name} is on {ghost.track.name}, not "
                                                f"{self.main.track.name}: no ghost.")
                    ghost, lap = None, None
                self._ghost, self._ghost_lap = ghost, lap
            self._ghost_car[0].visible = self._ghost is not None
            self._update_reference()
            self._show(self._time.value)

    def _update_reference(self) -> None:
        """The reference the telemetry compares against: the ghost's lap, else the plan."""
        tel = self._telemetry
        ref_speed = np.full(len(tel.s_m), np.nan)
        ref_steer = np.full(len(tel.s_m), np.nan)
        if self._ghost is not None and self._ghost_lap is not None:
            ghost = self._ghost.telemetry(self._ghost_lap, self.config.telemetry_ds_m)
            delta = time_delta(tel, ghost.s_m, ghost.t_s)
            reach = tel.s_m <= ghost.s_m[-1]
            delta[~reach] = np.nan
            ref_speed = np.interp(tel.s_m, ghost.s_m, ghost.speed_mps)
            ref_steer = np.interp(tel.s_m, ghost.s_m, ghost.steer_rad)
            ref_speed[~reach] = np.nan
            ref_steer[~reach] = np.nan
            self._ghost_note.content = (f"Ghost: {self._ghost.path.name}, "
                                        f"{self._ghost_lap.label()}. The time delta is to it.")
        elif self.main.raceline is not None:
            line = self.main.raceline
            delta = time_delta(tel, tel.s_m, reference_clock(line, tel.s_m))
            ref_speed = np.interp(tel.s_m, line.s_m, line.vx_mps)
            ref_steer = np.interp(tel.s_m, line.s_m, line.delta_rad)
            self._ghost_note.content = ("No ghost: the reference is the racing line's plan "
                                        f"({line.lap_time_s:.2f} s).")
        else:
            delta = np.full(len(tel.s_m), np.nan)
            self._ghost_note.content = "No ghost and no racing line in the log: no time delta."
        self._reference = {"speed": ref_speed, "steer": ref_steer, "delta": delta}
        lap = self._lap
        rows = slice(lap.first_row, lap.end_row)
        g_lat = self.main.states["ay"][rows] / GRAVITY_MPS2
        g_lon = self.main.states["ax"][rows] / GRAVITY_MPS2
        ok = np.isfinite(g_lat) & np.isfinite(g_lon)
        order = np.argsort(g_lat[ok], kind="stable")
        self._gg = (g_lat[ok][order], g_lon[ok][order])
        self._gg_rows = np.flatnonzero(ok)[order]
        self._update_charts(force=True, rescale=True)

    def _instruction_table(self) -> str:
        ins = self.main.instructions
        picked = self.main.instructions_in(self._lap)
        if not len(picked):
            coach = self.main.metadata.get("coach", "none")
            return f"No instructions in this lap (coach: {coach})."
        lines = ["| time, s | distance, m | instruction | source | p |", "|---|---|---|---|---|"]
        for i in picked:
            row = int(ins.row[i])
            p = ins.probability[i]
            lines.append(f"| {ins.t_s[i] - self._lap.start_t_s:.1f} | "
                         f"{self.main.states['s'][row]:.0f} | {ins.category[i]} | "
                         f"{ins.source[i]} | {'' if not np.isfinite(p) else f'{p:.2f}'} |")
        return "\n".join(lines)

    # ---- replay ---------------------------------------------------------------------------

    def _toggle(self) -> None:
        with self._lock:
            self._playing = not self._playing
            self._play.label = "Pause" if self._playing else "Play"

    def _play_loop(self) -> None:
        period = 1.0 / self.config.frame_rate_hz
        last = time.perf_counter()
        while True:
            time.sleep(period)
            now = time.perf_counter()
            step, last = now - last, now
            if not self._playing:
                continue
            with self._lock:
                rate = float(self._speed.value.rstrip("x"))
                t = self._time.value + step * rate
                if t >= self._time.max:
                    laps = self._drawable_laps(self.main)
                    later = [lp for lp in laps if lp.lap > self._lap.lap]
                    if later:
                        self._laps.value = later[0].label()  # runs _select_lap
                    else:
                        self._toggle()
                    continue
                self._time.value = round(t / 0.02) * 0.02

    def _show(self, t_lap: float) -> None:
        with self._lock:
            session, lap = self.main, self._lap
            row = session.row_at(lap, t_lap)
            position, wxyz = session.pose(row)
            root, wheels, label = self._car
            root.position, root.wxyz = position, wxyz
            steer = float(session.controls["steer"][row])
            if np.isfinite(steer):
                for k in (0, 1):
                    wheels[k].wxyz = quaternion_zyx(0.0, 0.0, steer)
            self._draw_trail(row)
            self._place_ghost(row)
            self._caption_at(row)
            self._readout.content = self._readout_text(row, t_lap)
            self._follow_camera(position, float(session.states["yaw"][row]))
            self._row = row
            self._update_charts(force=not self._playing)

    def _draw_trail(self, row: int) -> None:
        s = self.main.states
        first = max(self._lap.first_row, row - int(self.config.trail_s * 50))
        rows = np.arange(first, row + 1, 5)
        if len(rows) < 2:
            rows = np.array([first, row]) if row > first else np.array([row, row])
        pts = np.column_stack([s["x"][rows], s["y"][rows], s["z"][rows] - 0.3])
        segments = np.stack([pts[:-1], pts[1:]], axis=1).astype(np.float32)
        speed = s["speed"][rows[:-1]]
        lo, hi = self._speed_span
        colours = speed_colours(np.clip((speed - lo) / (hi - lo), 0.0, 1.0))
        colours = np.repeat(colours[:, None, :], 2, axis=1)
        self.server.scene.add_line_segments("/trail", segments, colours, thickness=5.0,
                                            thickness_units="screen")

    def _place_ghost(self, row: int) -> None:
        root, wheels, label = self._ghost_car
        if self._ghost is None or self._ghost_lap is None:
            root.visible = False
            self._ghost_gap = None
            return
        station = float(self.main.station(self._lap)[row - self._lap.first_row])
        position, wxyz, ghost_clock = self._ghost.pose_at_station(self._ghost_lap, station)
        self._ghost_gap = float(self.main.states["t"][row] - self._lap.start_t_s - ghost_clock)
        if self._ghost_by.value != GHOST_PLACEMENT[0]:
            t_lap = float(self.main.states["t"][row] - self._lap.start_t_s)
            position, wxyz = self._ghost.pose(self._ghost.row_at(self._ghost_lap, t_lap))
        root.visible = True
        root.position, root.wxyz = position, wxyz

    def _caption_at(self, row: int) -> None:
        ins = self.main.instructions
        t = self.main.states["t"][row]
        picked = self.main.instructions_in(self._lap)
        fresh = [i for i in picked if 0.0 <= t - ins.t_s[i] <= self.config.caption_s]
        label = self._car[2]
        if not fresh:
            self._caption.content = "Coach: (silent)"
            label.visible = False
            return
        i = fresh[-1]
        p = ins.probability[i]
        said = f"**{str(ins.category[i]).replace('_', ' ').upper()}**"
        prob = f", p {p:.2f}" if np.isfinite(p) else ""
        self._caption.content = (f"Coach says {said} (source: {ins.source[i]}{prob}) at "
                                 f"{ins.t_s[i] - self._lap.start_t_s:.1f} s")
        label.text = f"{str(ins.category[i]).replace('_', ' ')} ({ins.source[i]})"
        label.visible = True

    def _readout_text(self, row: int, t_lap: float) -> str:
        s, c = self.main.states, self.main.controls
        k = int(np.clip(np.searchsorted(self._telemetry.s_m, s["s"][row]), 0,
                        len(self._telemetry.s_m) - 1))
        delta = self._reference["delta"][k] if self._reference else np.nan
        gap = "" if getattr(self, "_ghost_gap", None) is None else \
            f" · ghost gap {self._ghost_gap:+.2f} s"
        return (f"{t_lap:6.2f} s · {s['s'][row]:5.0f} m · {s['speed'][row] * KMH_PER_MPS:5.1f} "
                f"km/h · throttle {100 * c['throttle'][row]:3.0f}% · brake "
                f"{100 * c['brake'][row]:3.0f}% · steer {np.degrees(c['steer'][row]):+5.1f} deg · "
                f"delta {delta:+.2f} s{gap} · wheels off {int(s['wheels_off'][row])}")

    def _camera_follow_changed(self) -> None:
        if not self._follow.value:
            cam = self.server.initial_camera
            cam.position, cam.look_at = self._overview
            for client in self.server.get_clients().values():
                client.camera.position, client.camera.look_at = self._overview
        else:
            self._show(self._time.value)

    def _follow_camera(self, position: np.ndarray, yaw: float) -> None:
        if not self._follow.value:
            return
        heading = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        eye = position - 16.0 * heading + np.array([0.0, 0.0, 7.0])
        target = position + 8.0 * heading
        if not self._playing:
            # a page that connects starts behind the car: a camera set on its connection alone
            # raced the page's own first pose, and a slow page (software WebGL under load)
            # stayed at the overview with the road a thin ribbon; not while playing, where a
            # new initial pose would be sent to every page each frame
            cam = self.server.initial_camera
            cam.position, cam.look_at = eye, target
        for client in self.server.get_clients().values():
            with client.atomic():
                client.camera.position = eye
                client.camera.look_at = target

    def _on_connect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            client.camera.far = self.server.initial_camera.far
            if self._follow.value and hasattr(self, "_row"):
                s = self.main.states
                position, _ = self.main.pose(self._row)
                self._follow_camera(position, float(s["yaw"][self._row]))

    def _update_charts(self, force: bool, rescale: bool = False) -> None:
        now = time.perf_counter()
        if not force and now - self._last_chart < 1.0 / self.config.chart_rate_hz:
            return
        self._last_chart = now
        tel, ref = self._telemetry, self._reference
        if ref is None:
            return
        row = getattr(self, "_row", self._lap.first_row)
        station = self.main.states["s"][row]
        k = int(np.clip(np.searchsorted(tel.s_m, station), 0, len(tel.s_m) - 1))

        def cursor(values):
            out = np.full(len(values), np.nan)
            out[k] = values[k]
            return out

        speed = tel.speed_mps * KMH_PER_MPS
        throttle, brake = 100 * tel.throttle, 100 * tel.brake
        steer = np.degrees(tel.steer_rad)
        charts = {"speed": (tel.s_m, speed, ref["speed"] * KMH_PER_MPS, cursor(speed)),
                  "pedals": (tel.s_m, throttle, brake, cursor(throttle)),
                  "steer": (tel.s_m, steer, np.degrees(ref["steer"]), cursor(steer)),
                  "delta": (tel.s_m, ref["delta"], cursor(ref["delta"]))}
        g_lat, g_lon = self._gg
        if len(g_lat):
            ring = np.clip(g_lat, -1.0, 1.0)
            half = np.sqrt(np.maximum(1.0 - ring ** 2, 0.0))
            half[np.abs(g_lat) > 1.0] = np.nan
            now_point = np.full(len(g_lat), np.nan)
            j = int(np.argmin(np.abs(self._gg_rows - (row - self._lap.first_row))))
            now_point[j] = g_lon[j]
            charts["gg"] = (g_lat, g_lon, half, -half, now_point)
        for name, data in charts.items():
            handle = self._charts[name]
            if rescale:
                # uPlot's auto range turns to NaN on a series with gaps: the y range is given
                handle.scales = {"x": {"time": False, "auto": True},
                                 "y": {"auto": False, "range": _span(data[1:])}}
            handle.data = data

    # ---- running --------------------------------------------------------------------------

    def stop(self) -> None:
        self._playing = False
        self.server.stop()


def serve(paths: list[Path], config: ViewerConfig = ViewerConfig(),
          first: Session | None = None, started_s: float | None = None) -> None:
    """Starts the viewer, prints its address, and serves until interrupted. ``started_s`` is
    the ``time.perf_counter()`` the open time is counted from (default: now)."""
    started_s = time.perf_counter() if started_s is None else started_s
    viewer = Viewer(paths, config, first=first)
    ready_s = time.perf_counter() - started_s
    print(f"viewer     {viewer.url}  ({len(paths)} log(s), ready in {ready_s:.1f} s; "
          "Ctrl-C stops)", flush=True)
    if not config.host.startswith("127.") and config.host not in ("localhost", "::1"):
        print(f"listening  on {config.host}: other machines can reach it", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.stop()

