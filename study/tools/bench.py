"""Benchmarks of the performance budgets in DESIGN.md (printed, never asserted by tests)."""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

import mujoco
import numpy as np

from sim.cars import Cars, Controls
from sim.world import build_world
from tracks import DEFAULT_TRACK
from tracks.catalog import load_track
from vehicles import DEFAULT_VEHICLE
from vehicles.params import load_vehicle

BUDGET_RATIO = 1.6
BUDGET_RT_ONE = 50.0
BUDGET_RT_BATCH = 250.0
REPEATS = 5


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            names = [line.split(":", 1)[1].strip() for line in f if line.startswith("model name")]
        cpu = names[0] if names else cpu
    except OSError:
        pass
    # the same cloud machine type runs several times faster or slower from day to day: a fixed
    # piece of pure-Python work puts each figure beside the speed it was measured at
    start = time.perf_counter()
    for _ in range(1_000_000):
        pass
    loop_ms = (time.perf_counter() - start) * 1e3
    return (f"machine    {cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"MuJoCo {mujoco.__version__}, numpy {np.__version__}; speed: an empty Python loop "
            f"of 10^6 in {loop_ms:.0f} ms")


def _rolling(cars: Cars) -> None:
    n = cars.n
    cars.reset(speed_mps=20.0)
    cars.set_controls(Controls(np.full(n, 0.01), np.full(n, 0.3), np.zeros(n)))
    cars.step(50)  # past the first steps' settling


def bench_sim(seconds: float = 5.0, batch: int = 64) -> str:
    """Bare MuJoCo step against the full vehicle step; real-time factors for 1 and N cars."""
    world = build_world(load_track(DEFAULT_TRACK), load_vehicle())
    dt = world.model.opt.timestep
    steps = max(int(seconds / dt), 100)

    cars = Cars(world, 1, nthread=1)
    model = world.model
    bare, full = [], []
    for _ in range(REPEATS):  # interleaved, so a busy spell of the machine hits both alike
        _rolling(cars)
        data = cars.batch.get_data(0)
        start = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(model, data)
        bare.append((time.perf_counter() - start) / steps)
        _rolling(cars)
        start = time.perf_counter()
        cars.step(steps)
        full.append((time.perf_counter() - start) / steps)
    bare_s, full_s = float(np.median(bare)), float(np.median(full))

    many = Cars(world, batch, nthread=2)
    batch_steps = max(steps // 4, 50)
    runs = []
    for _ in range(REPEATS):  # a shared machine is noisy: the median of a few runs, and the spread
        _rolling(many)
        start = time.perf_counter()
        many.step(batch_steps)
        runs.append((time.perf_counter() - start) / batch_steps)
    batch_s = float(np.median(runs))
    spread = batch * dt / max(runs), batch * dt / min(runs)

    ratio = full_s / bare_s
    rt_one = dt / full_s
    rt_batch = batch * dt / batch_s

    def verdict(ok: bool) -> str:
        return "within budget" if ok else "OVER BUDGET"

    return "\n".join([
        machine(),
        f"model      {world.model.nv} dof, time step {dt * 1000:g} ms, Thunderhill West",
        f"bare       mj_step {bare_s * 1e6:8.1f} us (medians of {REPEATS} runs)",
        f"full       step    {full_s * 1e6:8.1f} us  ratio {ratio:5.2f} (budget <= "
        f"{BUDGET_RATIO:g}, {verdict(ratio <= BUDGET_RATIO)})",
        f"one car    {rt_one:8.1f} x real time on one core (budget >= {BUDGET_RT_ONE:g}, "
        f"{verdict(rt_one >= BUDGET_RT_ONE)})",
        f"{batch:3d} cars    {rt_batch:8.1f} x real time in total on two threads, median of "
        f"{REPEATS} (range {spread[0]:.0f} to {spread[1]:.0f}; {batch_s * 1e6 / batch:.1f} us per "
        f"car step; budget >= {BUDGET_RT_BATCH:g}, {verdict(rt_batch >= BUDGET_RT_BATCH)})",
    ])


BUDGET_RACELINE_S = 30.0


def bench_raceline(track_name: str = DEFAULT_TRACK, ds_m: float = 2.5) -> str:
    """Cold-start minimum-time solve of a track: model building and IPOPT, against the budget."""
    from drivers.raceline import RacelineSettings, solve_raceline

    start = time.perf_counter()
    track = load_track(track_name)
    line, report = solve_raceline(track, load_vehicle(), RacelineSettings(ds_m=ds_m))
    total_s = time.perf_counter() - start
    ok = total_s <= BUDGET_RACELINE_S
    return "\n".join([
        machine(),
        f"track      {track.name}, {report.stations} stations of {report.ds_m:.2f} m, cold start",
        f"build      {report.build_s:6.1f} s (CasADi model, QSS start)",
        f"solve      {report.solve_s:6.1f} s, {report.iterations} IPOPT iterations ({report.status})",
        f"total      {total_s:6.1f} s wall (budget <= {BUDGET_RACELINE_S:g} s, "
        f"{'within budget' if ok else 'OVER BUDGET'}; no compiled-code cache is used)",
        f"lap        {line.lap_time_s:.2f} s; quasi-steady-state check {report.qss_lap_time_s:.2f} s",
    ])


BUDGET_NMPC_MEDIAN_MS = 5.0
BUDGET_NMPC_P99_MS = 20.0


def bench_expert(track_name: str = DEFAULT_TRACK, seconds: float = 40.0) -> str:
    """Closed-loop NMPC solve times of the expert on the simulator, with its fallback count."""
    from drivers.expert import ExpertDriver
    from drivers.raceline import resolve_raceline
    from sim.run import drive

    track, params = load_track(track_name), load_vehicle()
    line, _ = resolve_raceline(track, params)
    start = time.perf_counter()
    expert = ExpertDriver(track, line, params)
    build_s = time.perf_counter() - start
    drive(build_world(track, params), expert, seconds)
    ms = np.array(expert.stats.solve_ms)
    median, p99 = float(np.median(ms)), float(np.percentile(ms, 99))
    ok = median <= BUDGET_NMPC_MEDIAN_MS and p99 <= BUDGET_NMPC_P99_MS
    return "\n".join([
        machine(),
        f"expert     {track.name}, {seconds:g} s from a standing start, {ms.size} solves "
        f"(planned every {1000 * expert.cfg.plan_period_s:.0f} ms over {expert.cfg.horizon_steps} "
        f"stages, {1000 * expert.cfg.step_s:.0f} ms each after the first)",
        f"build      {build_s:.1f} s (compiling on the first run, then loaded from the cache)",
        f"solve      median {median:.1f} ms, 99th percentile {p99:.1f} ms, max {ms.max():.1f} ms "
        f"(budget {BUDGET_NMPC_MEDIAN_MS:g} / {BUDGET_NMPC_P99_MS:g} ms, "
        f"{'within budget' if ok else 'OVER BUDGET'})",
        f"fallbacks  {expert.stats.fallbacks} failed solves; {expert.stats.starter_steps} "
        f"low-speed starter periods; {expert.stats.recoveries} recovery periods (off the track)",
    ])


BUDGET_COACH_DECISION_MS = 2.0
BUDGET_COACH_BATCH_PER_S = 10_000.0


def bench_coach(checkpoint: str | None = None) -> str:
    """The online coach's decision latency on one core (the network alone, and with the window
    and local map built from the car's state, as in the loop) and batched inference throughput."""
    import torch

    from coach.features import (HISTORY_FEATURES, HISTORY_STEPS, MAP_FEATURES, MAP_POINTS,
                                POLYLINES)
    from coach.checkpoint import Checkpoint, load_checkpoint
    from coach.coaching import shipped_coach
    from coach.model import CoachNet, ModelConfig, Normaliser, predict
    from coach.online import Coach, ModelTeacher
    from drivers.raceline import resolve_raceline
    from drivers.scripted import PathFollower
    from sim.driver import Observation
    from sim.laps import LapTimer

    path = checkpoint or shipped_coach()
    if path is not None:
        ckpt, source = load_checkpoint(path), str(path)
    else:
        k = len(HISTORY_FEATURES)
        norm = Normaliser(np.zeros(k), np.ones(k), np.zeros(4), np.ones(4), 50.0, 30.0, 10.0)
        # untrained: its outputs mean nothing, so none are corrected (class weights of 1)
        ckpt, source = Checkpoint(CoachNet(ModelConfig()).eval(), norm, 0.5, {}, np.ones(5)), \
            "an untrained network of the default architecture"
    rng = np.random.default_rng(0)
    history = rng.standard_normal((HISTORY_STEPS, len(HISTORY_FEATURES)))
    polylines = 30.0 * rng.standard_normal((len(POLYLINES), MAP_POINTS, len(MAP_FEATURES)))
    torch.set_num_threads(1)
    coach = Coach(ckpt)  # every call decides (the network and the rule)
    for _ in range(50):
        coach.decide(history, polylines)
    ms = []
    for _ in range(1000):
        start = time.perf_counter()
        coach.decide(history, polylines)
        ms.append(1e3 * (time.perf_counter() - start))
    ms = np.array(ms)
    # the whole online step: state buffer, window, local map and network for one car
    track, params = load_track(DEFAULT_TRACK), load_vehicle()
    line, _ = resolve_raceline(track, params)
    cars = Cars(build_world(track, params), 1)
    cars.reset(speed_mps=30.0)
    timer = LapTimer(track, 1)
    follower = PathFollower(track, speed_mps=30.0, lateral_g=0.6,
                            wheelbase_m=params.chassis.wheelbase_m)
    teacher = ModelTeacher(Coach(ckpt), track, line)
    loop_ms = []
    for k in range(HISTORY_STEPS + 300):
        for step in range(5):  # five control periods of 20 ms: the next 10 Hz tick
            state = cars.state()
            pos, _ = timer.update(state.t, np.column_stack([state.x, state.y]),
                                  state.patch_xy, state.valid)
            obs = Observation(state, pos)
            controls = follower.act(obs)
            if step == 0:
                start = time.perf_counter()
                teacher.watch(obs, controls.throttle, controls.brake)
                if k >= HISTORY_STEPS + 50:
                    loop_ms.append(1e3 * (time.perf_counter() - start))
            cars.set_controls(controls)
            cars.step()
    if teacher.last_window is None or teacher.last_window[0] < float(state.t[0]) - 0.2:
        raise RuntimeError("bench coach: the watched car stopped (its ticks were not measured)")
    loop_ms = np.array(loop_ms)
    torch.set_num_threads(min(2, os.cpu_count() or 1))
    n = 20_000
    hist = rng.standard_normal((n, HISTORY_STEPS, len(HISTORY_FEATURES)))
    maps = 30.0 * rng.standard_normal((n, len(POLYLINES), MAP_POINTS, len(MAP_FEATURES)))
    predict(ckpt.net, ckpt.norm, hist[:4096], maps[:4096], np.ones(maps.shape[:3], bool)[:4096],
            ckpt.class_weights)
    start = time.perf_counter()
    predict(ckpt.net, ckpt.norm, hist, maps, np.ones(maps.shape[:3], bool), ckpt.class_weights)
    per_s = n / (time.perf_counter() - start)
    ok = np.median(loop_ms) <= BUDGET_COACH_DECISION_MS and per_s >= BUDGET_COACH_BATCH_PER_S
    return "\n".join([
        machine(),
        f"coach      {source}; torch {torch.__version__}",
        f"decision   one window, one core: median {np.median(ms):.2f} ms, 99th percentile "
        f"{np.percentile(ms, 99):.2f} ms (the network and the rule)",
        f"online     one 10 Hz tick in the loop, one car, one core: median "
        f"{np.median(loop_ms):.2f} ms, 99th percentile {np.percentile(loop_ms, 99):.2f} ms "
        f"(window and local map built, network, rule; budget {BUDGET_COACH_DECISION_MS:g} ms)",
        f"batched    {per_s:,.0f} windows/s on {torch.get_num_threads()} threads, batches of "
        f"4096 (budget {BUDGET_COACH_BATCH_PER_S:,.0f}); "
        f"{'within budget' if ok else 'OVER BUDGET'}",
    ])


BUDGET_STUDENT_LAP_CORE_S = 3.0


def bench_students(students: int = 2, laps: int = 2, seed: int = 0) -> str:
    """Core-seconds per student lap of the default track with logging: ``students`` sampled
    students driven together for ``laps`` laps in this process (the students' planner loaded
    from the cache or compiled first, outside the measurement), CPU time of the process over
    the laps completed."""
    import tempfile

    from drivers.profiles import sample_population
    from study.experiment.session import Session, drive_session, resolve_line

    line = str(resolve_line(DEFAULT_TRACK, DEFAULT_VEHICLE))
    # one lap of one student first: the planner's compiled solver built or loaded, the imports
    # made (what a study's worker pays once)
    with tempfile.TemporaryDirectory(prefix="trackcoach-bench-students-") as tmp:
        warm = Session(line=line, profiles=tuple(sample_population(1, seed + 1)),
                       duration_s=2.0, logs=(f"{tmp}/warm.mcap",))
        start = time.perf_counter()
        drive_session(warm)
        setup_s = time.perf_counter() - start
        profiles = tuple(sample_population(students, seed))
        session = Session(line=line, profiles=profiles, laps=laps, seed=seed,
                          logs=tuple(f"{tmp}/student_{i}.mcap" for i in range(students)))
        cpu0, wall0 = time.process_time(), time.perf_counter()
        driven = drive_session(session)
        cpu_s, wall_s = time.process_time() - cpu0, time.perf_counter() - wall0
    done = len(driven.result.laps)
    simulated = float(driven.result.samples["t"][-1, 0]) if driven.result.samples["t"].size \
        else 0.0
    per_lap = cpu_s / max(done, 1)
    # the students' motor programs: the share of the lap their NMPC solves take
    solve_ms = np.concatenate([np.asarray(st.solve_ms, dtype=float)
                               for st in driven.driver.students.planner_stats])
    solves_s = float(solve_ms.sum()) / 1e3
    ok = done > 0 and per_lap <= BUDGET_STUDENT_LAP_CORE_S
    return "\n".join([
        machine(),
        f"students   {students} sampled (seed {seed}) x {laps} laps, logged; {done} laps "
        f"completed in {simulated:.0f} s simulated",
        f"setup      {setup_s:.1f} s wall (imports, world, planner compiled or loaded; once a "
        f"worker)",
        f"driven     {cpu_s:.1f} core-s ({wall_s:.1f} s wall)",
        f"solves     {solve_ms.size} NMPC solves, mean "
        f"{solve_ms.mean() if solve_ms.size else 0:.2f} ms: {solves_s:.1f} s wall, "
        f"{100 * solves_s / max(wall_s, 1e-9):.0f}% of the drive",
        f"per lap    {per_lap:.2f} core-s per student lap (budget {BUDGET_STUDENT_LAP_CORE_S:g}); "
        f"{'within budget' if ok else 'OVER BUDGET'}",
    ])


BUDGET_STUDY_S = 600.0


def bench_study(study: str = "paper", workers: int = 2, directory: str | None = None) -> str:
    """The whole study (drive every subject, read the logs, write the report) from an empty
    folder, timed against the budget (the default study, 15 subjects of 12 laps, on two cores)."""
    import tempfile

    from sim.logs.schema import software_version
    from study.analysis.outcomes import read_trials
    from study.analysis.report import write_report
    from study.experiment.protocol import load_study
    from study.experiment.runner import run_study

    cfg = load_study(study)
    with tempfile.TemporaryDirectory(prefix="trackcoach-bench-study-") as tmp:
        out = Path(directory or tmp)
        start = time.perf_counter()
        logs = run_study(cfg, out, workers=workers)
        driven_s = time.perf_counter() - start
        write_report(cfg, read_trials(cfg, logs), out / "report", software_version(), driven_s)
        total_s = time.perf_counter() - start
    laps = cfg.runs * cfg.laps
    return "\n".join([
        machine(),
        f"study      {cfg.name}: {cfg.runs} sessions x {cfg.laps} laps on {workers} "
        f"workers",
        f"driven     {driven_s:.0f} s ({driven_s * workers / laps:.2f} core-s per subject-lap)",
        f"report     {total_s - driven_s:.1f} s (logs read, statistics, figures)",
        f"total      {total_s:.0f} s (budget {BUDGET_STUDY_S:.0f} s); "
        f"{'within budget' if total_s <= BUDGET_STUDY_S else 'OVER BUDGET'}",
    ])


BUDGET_VIEW_OPEN_S = 3.0


def bench_view(log: str, repeats: int = 3) -> str:
    """Seconds from ``trackcoach view LOG`` starting to its printed address (the scene, the car
    and the charts built and served), in a fresh process each time, against the budget for a
    12-lap session log."""
    import socket
    import subprocess
    import sys

    from study.review.replay import check_logs, load_session

    path = check_logs([log])[0]
    session = load_session(path)
    finished = sum(lap.finished for lap in session.laps)
    times = []
    for _ in range(max(1, repeats)):
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            port = probe.getsockname()[1]
        start = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-m", "study.cli", "view", str(path), "--port",
                                 str(port)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True)
        try:
            for line in proc.stdout:
                if line.startswith("viewer"):
                    times.append(time.perf_counter() - start)
                    break
            else:
                raise RuntimeError(f"view exited without serving {path}")
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    worst = max(times)
    return "\n".join([
        machine(),
        f"log        {path} ({finished} laps finished, {len(session.states['t'])} states)",
        f"open       {' '.join(f'{t:.2f}' for t in times)} s from the command to its address",
        f"worst      {worst:.2f} s (budget {BUDGET_VIEW_OPEN_S:.0f} s for a 12-lap session); "
        f"{'within budget' if worst <= BUDGET_VIEW_OPEN_S else 'OVER BUDGET'}",
    ])


def bench_logs(log: str) -> str:
    """A session log in both encodings, in one run: bytes per lap, and seconds to read its
    states and controls into arrays (``read_log``, and the column reader for the viewer's
    fields), JSON against protobuf. The log is converted to the other encoding in a temporary
    folder (``sim.logs.convert``)."""
    import tempfile

    from sim.logs.columns import read_numeric
    from sim.logs.convert import convert_log
    from sim.logs.reader import read_log
    from sim.logs.schema import TOPIC_CONTROLS, TOPIC_LAP, TOPIC_STATE, TOPIC_TF
    from study.review.replay import CONTROL_FIELDS, STATE_FIELDS

    path = Path(log)
    head = read_log(path, topics=[TOPIC_LAP, TOPIC_CONTROLS])
    laps = len(head.topics.get(TOPIC_LAP, {}).get("lap", []))
    mine = head.encodings.get(TOPIC_CONTROLS, "json")
    theirs = "json" if mine == "protobuf" else "protobuf"
    high_rate = [TOPIC_STATE, TOPIC_CONTROLS]
    wanted = {TOPIC_STATE: STATE_FIELDS, TOPIC_CONTROLS: CONTROL_FIELDS}
    with tempfile.TemporaryDirectory() as tmp:
        other = Path(tmp) / "other.mcap"
        start = time.perf_counter()
        convert_log(path, other, theirs)
        convert_s = time.perf_counter() - start
        files = {mine: path, theirs: other}
        rows, results = [], {}
        for encoding in ("json", "protobuf"):
            file = files[encoding]
            start = time.perf_counter()
            full = read_log(file, topics=high_rate)
            read_s = time.perf_counter() - start
            start = time.perf_counter()
            read_numeric(file, wanted)
            columns_s = time.perf_counter() - start
            size = file.stat().st_size
            results[encoding] = (size, read_s, columns_s)
            states = len(full.topics[TOPIC_STATE]["t"])
            rows.append(f"{encoding:10s} {size / max(laps, 1) / 1e6:6.2f} MB a lap "
                        f"({size / 1e6:.1f} MB); read_log of its {states} states and controls "
                        f"{read_s:6.2f} s; the column reader (the viewer's fields) "
                        f"{columns_s:5.2f} s")
        high = read_log(files["protobuf"], topics=[*high_rate, TOPIC_TF])
    (js, js_read, js_cols), (pb, pb_read, pb_cols) = results["json"], results["protobuf"]
    floor = _lossless_floor_bytes(high.topics)
    return "\n".join([
        machine(),
        f"log        {path} ({laps} laps; converted to the other encoding in {convert_s:.1f} s)",
        *rows,
        f"share      protobuf {pb / js:.2f} of JSON's bytes (aim 0.20); read_log "
        f"{pb_read / js_read:.3f} of JSON's time (aim 0.10); the column reader "
        f"{pb_cols / js_cols:.2f} of JSON's",
        f"floor      the high-rate topics' messages alone, as columns coded for size with "
        f"nothing lost (each float column XOR'd with its previous sample, in byte planes, "
        f"zstd 19; no player reads that): {floor / 1e6:.1f} MB, {floor / js:.2f} of the JSON "
        f"log's bytes",
    ])


def _lossless_floor_bytes(topics: dict[str, dict[str, np.ndarray]]) -> int:
    """Bytes of the topics' columns coded for size without losing a bit (no reader but this
    measure reads it): what any lossless log of these values could hope to approach. Each
    float column's samples are XOR'd with the one before (the bits a smooth signal keeps cancel
    out) and laid out byte plane by byte plane before zstd at level 19."""
    import zstandard

    from sim.logs.schema import LOG_TIME_COLUMN

    compress = zstandard.ZstdCompressor(level=19).compress
    total = 0
    for columns in topics.values():
        for name, column in columns.items():
            if name == LOG_TIME_COLUMN:
                continue  # every log's record headers carry it, outside the messages
            values = np.ascontiguousarray(column)
            if values.dtype == object:
                values = np.array(values.tolist(), dtype="S")
            if values.dtype.kind == "f":
                bits = values.astype(np.float64).view(np.uint64)
                bits = np.concatenate([bits[:1], bits[1:] ^ bits[:-1]])
                values = bits.view(np.uint8).reshape(len(bits), -1, 8).transpose(2, 1, 0)
            total += len(compress(np.ascontiguousarray(values).tobytes()))
    return total
