"""``dobdrive bench``: speed measured as ratios (interleaved repeats, medians, the machine load beside them).

Each part times a pair (or more) of things side by side, alternating them
``--repeat`` times, and reports medians and their ratio against the bound the
project holds itself to:

``startup``
    a whole ``dobdrive run --host none`` process (60 s simulated) and ``dobdrive
    --help`` against ``python -c "import numpy, scipy.linalg"``.
``setup``
    ``dobdrive table2`` on the SUMO host against ``dobdrive table2 --host none``
    plus the floor libsumo alone sets: a script without dobdrive code making
    table2's 8 loads and 48,000 steps of one ``moveToXY`` and one
    ``simulationStep`` (SUMO's default match radius; once more with the host's).
``loop``
    the engine's loop without a world (steps/s) against the plain-float floor
    (:mod:`dobdrive.scenarios.cli.bench_floor`: the same per-step work in plain Python, no
    dobdrive objects), interleaved, and the batched sweep core (case-steps/s),
    in this process.
``batch``
    a 2,000-case and a 10,000-case Monte Carlo ``dobdrive sweep`` process
    against one ``dobdrive run`` process, interleaved (the 10,000-case one in
    seconds too).
``hosted``
    the SUMO-hosted loop (20 vehicles) against bare libsumo stepping with one
    ``moveToXY`` per step along the very poses the hosted run produced, and
    the share of the hosted loop that is the project's own Python (the hosted
    loop less a replay of every libsumo call it makes).
``stream``
    a run streamed live to a rerun viewer (a headless ``rerun`` server on
    127.0.0.1) against the same run without a viewer: CPU time of the running
    process (all its threads, rerun's included), wall time beside it.
``sweep``
    an 81-case sweep on the per-case engine path (``--batch off``, two worker
    processes), with the worker start-up it pays.
``soak``
    peak memory (the process's own resident set, from ``wait4``) of a long
    ``dobdrive run`` against a 60 s one: without SUMO an hour, and the SUMO
    ``traffic-loop`` for 10 minutes by default; ``--soak-full`` runs the day
    (86,400 s without SUMO) and the SUMO hour.  Where the long run fits in
    memory (up to an hour) it is run once more in this process with its whole
    trace kept, and the two summaries must be the same bits.

Timed tests would be flaky on shared machines; the bounds are checked here,
where a number comes with the load it was measured under.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from dobdrive.agent.choices import BENCH_PARTS, HOSTS
from dobdrive.scenarios.cli.bench_libsumo_floor import libsumo_floor_command, table2_floor_loads
from dobdrive.scenarios.cli.bench_memory import peak_rss

__all__ = ["run_bench", "PARTS", "BOUNDS"]

PARTS = BENCH_PARTS

# figure name -> (bound, what it bounds); a figure is "ok" when it is <= its bound
BOUNDS = {
    "startup.run_ratio": (2.0, "a whole 60 s `dobdrive run --host none` / `python -c 'import numpy, scipy.linalg'`"),
    "startup.help_ratio": (1.0, "`dobdrive --help` / `python -c 'import numpy, scipy.linalg'`"),
    "setup.table2_ratio": (2.0, "`dobdrive table2` (SUMO) / `dobdrive table2 --host none`"),
    "setup.table2_floor_ratio": (1.25, ("`dobdrive table2` (SUMO) / (`table2 --host none` + the libsumo floor: its 8 "
                                        "loads, 48,000 x one moveToXY + one simulationStep, no dobdrive code)")),
    "batch.mc2000_ratio": (4.0, "2,000-case Monte Carlo sweep / one `dobdrive run --host none`"),
    "batch.mc10000_s": (10.0, "10,000-case Monte Carlo sweep, whole process [s] ('in seconds')"),
    "batch.mc10000_ratio": (6.0, "10,000-case Monte Carlo sweep (20,000 runs) / one `dobdrive run --host none`"),
    "loop.engine_floor_ratio": (2.0, "engine step without a world / the plain-float loop doing its work (pd+dob)"),
    "hosted.ratio": (1.15, "SUMO-hosted loop / bare libsumo stepping with one moveToXY (20 vehicles)"),
    "hosted.python_share": (0.25, "share of the SUMO-hosted loop that is the project's own Python"),
    "stream.ratio": (1.2, "a SUMO-hosted run streamed live to rerun / the same run without (CPU time of the process)"),
    "soak.none_rss_ratio": (1.5, "peak memory of a long `run --host none` (1 h; --soak-full: 24 h) / a 60 s one"),
    "soak.sumo_rss_ratio": (1.5, "peak memory of a long SUMO `traffic-loop` run (10 min; --soak-full: 1 h) / a 60 s one"),
}
LOOP_PAIRS = 9  # engine/floor pairs the loop part times at least
MC_RANGES = ["speed_kmh=50:90", "mass_kg=1600:3200", "friction=0.5:1", "wind_n=0:1000"]
SOAK_S = {False: {"none": 3600.0, "sumo": 600.0}, True: {"none": 86400.0, "sumo": 3600.0}}  # --soak-full: True
SOAK_QUICK_S = {"none": 600.0, "sumo": 30.0}  # --quick: the mechanism, not the figures (against 10 s runs)
SOAK_SUMMARY_KEYS = ("status", "steps", "rms_lateral_m", "max_lateral_m", "zone_rms_lateral_m", "slowed_fraction",
                     "min_speed_kmh")


def _dobdrive() -> list[str]:
    """How to start the command line: the installed ``dobdrive`` script next to this Python, else ``-m``."""
    script = Path(sys.executable).with_name("dobdrive")
    if script.exists():
        return [str(script)]
    found = shutil.which("dobdrive")
    return [found] if found else [sys.executable, "-m", "dobdrive.scenarios.cli"]


def _timed(command: list[str], cwd: str) -> float:
    started = time.perf_counter()
    done = subprocess.run(command, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - started
    if done.returncode != 0:
        tail = (done.stderr or "").strip().splitlines()[-1:] or [""]
        raise RuntimeError(f"bench: `{' '.join(command[-6:])}` exited {done.returncode}: {tail[0]}")
    return wall


def _interleaved(commands: dict[str, list[str]], repeat: int, cwd: str, warm: bool = True) -> dict[str, list[float]]:
    """Wall times of each command, alternating them ``repeat`` times (after one untimed warm-up round)."""
    if warm:
        for command in commands.values():
            _timed(command, cwd)
    walls: dict[str, list[float]] = {name: [] for name in commands}
    for _ in range(repeat):
        for name, command in commands.items():
            walls[name].append(_timed(command, cwd))
    return walls


def _median(values) -> float:
    return float(statistics.median(values))


# -- parts ---------------------------------------------------------------------------------------------------

def _startup(repeat: int, quick: bool, work: str, progress) -> dict:
    dobdrive = _dobdrive()
    walls = _interleaved({
        "imports": [sys.executable, "-c", "import numpy, scipy.linalg"],
        "run": dobdrive + ["run", "--host", "none", "--no-progress"],
        "help": dobdrive + ["--help"],
    }, repeat, work)
    base = _median(walls["imports"])
    return {"imports_s": base, "run_s": _median(walls["run"]), "help_s": _median(walls["help"]),
            "run_ratio": _median(walls["run"]) / base, "help_ratio": _median(walls["help"]) / base,
            "walls_s": walls}


def _setup(repeat: int, quick: bool, work: str, progress) -> dict:
    """``table2`` in SUMO against ``table2 --host none`` and the floor libsumo alone sets (two floors: moveToXY as
    SUMO's defaults have it, the figure with the bound, and with the host's own match radius)."""
    dobdrive = _dobdrive()
    loads = table2_floor_loads()
    walls = _interleaved({
        "none": dobdrive + ["table2", "--host", "none", "--no-progress"],
        "sumo": dobdrive + ["table2", "--no-progress"],
        "floor": libsumo_floor_command(loads, work),
        "own_floor": libsumo_floor_command(table2_floor_loads(own_radius=True), work, "libsumo_own_floor"),
    }, max(1, repeat if not quick else 1), work)
    none_s, sumo_s, floor_s = _median(walls["none"]), _median(walls["sumo"]), _median(walls["floor"])
    own_s = _median(walls["own_floor"])
    # ratios of each round's neighbours (a drifting load cancels), then the median
    rounds = list(zip(walls["none"], walls["sumo"], walls["floor"], walls["own_floor"]))
    return {"table2_none_s": none_s, "table2_sumo_s": sumo_s, "table2_ratio": sumo_s / none_s,
            "libsumo_floor_s": floor_s, "libsumo_own_floor_s": own_s, "floor_loads": len(loads),
            "floor_steps": sum(load["steps"] for load in loads),
            "table2_floor_ratio": _median([s / (n + f) for n, s, f, _ in rounds]),
            "table2_own_floor_ratio": _median([s / (n + o) for n, s, _, o in rounds]),
            "libsumo_floor_ratio": (none_s + floor_s) / none_s, "libsumo_share": floor_s / sumo_s, "walls_s": walls}


def _engine_and_floor(scenario, floor_first: bool) -> tuple[int, float, float]:
    """One pair: the engine's loop on ``scenario`` under ``pd+dob`` and the plain-float floor on the same case,
    in the order asked; (samples, the engine loop's wall time [s], the floor's [s])."""
    from dobdrive.agent.engine import run
    from dobdrive.scenarios.api import build_case
    from dobdrive.scenarios.cli.bench_floor import floor_inputs, plain_float_loop

    case = build_case(scenario, "pd+dob").case
    inputs = floor_inputs(case)
    if floor_first:
        _, floor_wall = plain_float_loop(inputs, case.steps)
    trace, _, _ = run(case)
    if not floor_first:
        _, floor_wall = plain_float_loop(inputs, case.steps)
    return case.steps, trace.extra["loop_wall_s"], floor_wall


def _loop(repeat: int, quick: bool, work: str, progress) -> dict:
    from dobdrive.agent.batch import run_batch
    from dobdrive.agent.engine import run
    from dobdrive.scenarios.api import build_case
    from dobdrive.scenarios.config import load_scenario
    from dobdrive.scenarios.sweep import Range, SweepSpec, case_scenario

    scenario = load_scenario("paper-ellipse")
    rates, floor_us, ratios = [], [], []
    # the engine and the plain-float floor side by side, in many short pairs (a run is some 50 ms, and this VM's
    # speed drifts within a second), each pair in the other order than the last; the median of the pairs' ratios
    for pair in range(max(3 * repeat, LOOP_PAIRS)):
        steps, engine_wall, floor_wall = _engine_and_floor(scenario, floor_first=bool(pair % 2))
        rates.append(steps / engine_wall)
        floor_us.append(1e6 * floor_wall / steps)
        ratios.append(engine_wall / floor_wall)
    # the real car's path (issue 24): a lag only (the exact ZOH with the angle a state), and the whole Autoware
    # actuator with its sensors (a stable controller: pd+pdob)
    real = {}
    for key, overrides, controller in (("lag", {"actuator": ["time_constant_s=0.27"]}, "pd+dob"),
                                       ("autoware", {"actuator": "autoware-sample", "sensors": "autoware-sample"},
                                        "pd+pdob")):
        runs = []
        for _ in range(repeat):
            case = build_case(scenario.with_overrides(**overrides), controller).case
            trace, _, _ = run(case)
            runs.append(trace.steps / trace.extra["loop_wall_s"])
        real[key] = _median(runs)
    samples = 200 if quick else 2000
    spec = SweepSpec("paper-crosswind", ("pd", "pd+dob"), samples=samples, ranges=tuple(Range.parse(text) for text in MC_RANGES))
    base = spec.base()
    cases = [build_case(case_scenario(base, params), controller).case
             for params in spec.cases() for controller in spec.controllers]
    batch_rates = []
    for _ in range(max(1, repeat // 2)):
        started = time.perf_counter()
        run_batch(cases)
        batch_rates.append(sum(c.steps for c in cases) / (time.perf_counter() - started))
    return {"engine_steps_per_s": _median(rates), "engine_step_us": 1e6 / _median(rates),
            "floor_step_us": _median(floor_us), "engine_floor_ratio": _median(ratios),
            "batch_runs": len(cases), "batch_case_steps_per_s": _median(batch_rates),
            "actuator_lag_steps_per_s": real["lag"], "actuator_autoware_steps_per_s": real["autoware"]}


def _batch(repeat: int, quick: bool, work: str, progress) -> dict:
    dobdrive = _dobdrive()
    samples = 200 if quick else 2000
    out_file = os.path.join(work, "mc.parquet")
    sweep = dobdrive + ["sweep", "--scenario", "paper-crosswind", "--samples", str(samples), "--ranges", *MC_RANGES,
                        "--out", out_file, "--force", "--no-progress"]
    commands = {"run": dobdrive + ["run", "--host", "none", "--no-progress"], "mc": sweep}
    if not quick:  # the 10,000-case sweep (20,000 runs) interleaved with the same single runs
        commands["mc10000"] = dobdrive + ["sweep", "--scenario", "paper-crosswind", "--samples", "10000", "--ranges",
                                          *MC_RANGES, "--out", os.path.join(work, "mc10k.parquet"), "--force",
                                          "--no-progress"]
    walls = _interleaved(commands, repeat, work)
    out = {"mc_samples": samples, "run_s": _median(walls["run"]), "mc_s": _median(walls["mc"]),
           f"mc{samples}_ratio": _median(walls["mc"]) / _median(walls["run"]), "walls_s": walls}
    if not quick:
        out["mc10000_s"] = _median(walls["mc10000"])
        out["mc10000_ratio"] = out["mc10000_s"] / out["run_s"]
        out["mc10000_walls_s"] = walls["mc10000"]
    return out


def _side_by_side(scenario, repeat: int) -> dict:
    """Per repeat: the SUMO-hosted loop, bare libsumo stepping along its poses, and a replay of all its libsumo
    calls, one after the other (CPU us per step: libsumo runs in this thread)."""
    from dobdrive.agent.engine import run
    from dobdrive.scenarios.api import build_case

    hosted, bare, replay = [], [], []
    steps = 0
    for _ in range(repeat):
        case = build_case(scenario, "pd+dob").case
        trace, _, _ = run(case)
        steps = trace.n
        hosted.append(1e6 * trace.extra["loop_cpu_s"] / steps)  # CPU time: steal and neighbours do not count
        x, y, heading = trace.world_pose(case.road)
        poses = list(zip(x.tolist(), y.tolist(), heading.tolist()))
        speeds = trace.speed_mps.tolist()
        for full, into in ((False, bare), (True, replay)):
            host = build_case(scenario, "pd+dob").case.host
            into.append(1e6 * host.time_libsumo(poses, speeds, full=full) / steps)
    return {"steps": steps, "hosted": hosted, "bare": bare, "replay": replay}


def _hosted(repeat: int, quick: bool, work: str, progress) -> dict:
    from dobdrive.scenarios.config import load_scenario

    duration = 10.0 if quick else 30.0
    scenario = load_scenario("paper-ellipse").with_overrides(host="sumo", traffic_vehicles=20, duration_s=duration,
                                                             start="rest")
    walls = _side_by_side(scenario, repeat)
    hosted, bare, replay = walls["hosted"], walls["bare"], walls["replay"]
    # ratios of each repeat's neighbours (a drifting load cancels), then the median
    ratios = [h / b for h, b in zip(hosted, bare)]
    shares = [max(0.0, h - r) / h for h, r in zip(hosted, replay)]
    return {"vehicles": 20, "steps": walls["steps"], "hosted_step_us": _median(hosted), "bare_step_us": _median(bare),
            "libsumo_calls_step_us": _median(replay), "python_step_us": _median([h - r for h, r in zip(hosted, replay)]),
            "ratio": _median(ratios), "python_share": _median(shares), "walls_us": walls}


def _stream(repeat: int, quick: bool, work: str, progress) -> dict:
    """A run streamed into a headless rerun receiver against the same run without it, in this process (wall
    time; the one-time ``import rerun`` is reported apart): the SUMO-hosted run people watch, and the run
    without SUMO."""
    from dobdrive.agent.engine import run
    from dobdrive.scenarios.api import build_case
    from dobdrive.scenarios.config import load_scenario
    from dobdrive.scenarios.output.recording import (
        LiveRecording,
        free_port,
        start_receiver,
        stop_receiver,
    )

    started = time.perf_counter()
    import rerun  # noqa: F401 - timed: what a first --view or --connect pays once

    import_s = time.perf_counter() - started
    duration = 20.0 if quick else 60.0
    port = free_port()
    receiver = start_receiver(port, os.path.join(work, "received.rrd"))
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    out = {"duration_s": duration, "import_rerun_s": import_s}
    try:
        for host, prefix in (("sumo", ""), ("none", "none_")):
            scenario = load_scenario("paper-crosswind").with_overrides(duration_s=duration, host=host)
            plain, streamed, plain_wall, streamed_wall = [], [], [], []
            for _ in range((repeat if quick else max(repeat, 5)) + 1):  # the first round warms both up
                # CPU time of this process, all its threads (rerun encodes and sends in its own): what the run
                # costs, not inflated by the receiver's process or the neighbours; wall time beside it
                cpu, wall = time.process_time(), time.perf_counter()
                run(build_case(scenario, "pd+dob").case)
                plain.append(time.process_time() - cpu)
                plain_wall.append(time.perf_counter() - wall)
                cpu, wall = time.process_time(), time.perf_counter()
                live = LiveRecording(url, scenario)
                run(build_case(scenario, "pd+dob", sink=live.sink("pd+dob")).case)
                live.close()
                streamed.append(time.process_time() - cpu)
                streamed_wall.append(time.perf_counter() - wall)
            plain, streamed, plain_wall, streamed_wall = plain[1:], streamed[1:], plain_wall[1:], streamed_wall[1:]
            out.update({f"{prefix}plain_cpu_s": _median(plain), f"{prefix}streamed_cpu_s": _median(streamed),
                        f"{prefix}ratio": _median([s / p for s, p in zip(streamed, plain)]),
                        f"{prefix}plain_wall_s": _median(plain_wall), f"{prefix}streamed_wall_s": _median(streamed_wall),
                        f"{prefix}wall_ratio": _median([s / p for s, p in zip(streamed_wall, plain_wall)]),
                        f"{prefix}stream_ms_per_sim_s": 1e3 * _median([s - p for s, p in zip(streamed, plain)]) / duration})
    finally:
        stop_receiver(receiver)
    return out


def _sweep(repeat: int, quick: bool, work: str, progress) -> dict:
    dobdrive = _dobdrive()
    n = 3 if quick else 9
    command = dobdrive + ["sweep", "--grid", f"speed_kmh=50:90:{n}", f"mass_kg=1600:3200:{n}", "--batch", "off",
                          "--workers", "2", "--controller", "pd+dob", "--no-progress", "--json"]
    walls = []
    worker_ready = []
    for _ in range(max(1, min(repeat, 3))):
        started = time.perf_counter()
        done = subprocess.run(command, cwd=work, capture_output=True, text=True)
        walls.append(time.perf_counter() - started)
        if done.returncode != 0:
            raise RuntimeError(f"bench: sweep exited {done.returncode}")
        summary = json.loads(done.stdout)
        if summary.get("steady_runs_per_s"):
            worker_ready.append(summary["wall_s"] - summary["ran"] / summary["steady_runs_per_s"])
    out = {"cases": n * n, "wall_s": _median(walls)}
    if worker_ready:
        out["worker_start_s"] = _median(worker_ready)
        out["worker_start_share"] = out["worker_start_s"] / out["wall_s"]
    return out


# -- the command ---------------------------------------------------------------------------------------------

def run_bench(args, progress) -> int:
    """``dobdrive bench``: measure the parts, print the figures (``--json``: every figure)."""
    parts = tuple(args.only) if args.only else PARTS
    repeat = 2 if args.quick and args.repeat == 5 else args.repeat
    load_before = os.getloadavg()
    results: dict[str, dict] = {}
    errors: dict[str, str] = {}
    with tempfile.TemporaryDirectory(prefix="dobdrive-bench-") as work:
        for part in [p for p in PARTS if p in parts]:
            progress(f"bench {part} ...")
            started = time.perf_counter()
            try:
                if part == "soak":
                    results[part] = _soak(repeat, args.quick, work, progress, full=bool(getattr(args, "soak_full", False)))
                else:
                    results[part] = PART_FUNCTIONS[part](repeat, args.quick, work, progress)
            except Exception as exc:  # noqa: BLE001 - one failing part does not hide the others
                errors[part] = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            results.get(part, {})["bench_wall_s"] = time.perf_counter() - started
    load_after = os.getloadavg()
    checks = []
    for name, (bound, what) in BOUNDS.items():
        part, key = name.split(".", 1)
        value = results.get(part, {}).get(key)
        if value is not None:
            checks.append({"figure": name, "value": value, "bound": bound, "ok": bool(value <= bound), "what": what})
    report = {
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
                    **_versions()},
        "load_before": list(load_before), "load_after": list(load_after), "repeat": repeat, "quick": bool(args.quick),
        "parts": results, "checks": checks, "errors": errors,
    }
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(_text(report))
    return 0 if not errors else 1


def _versions() -> dict:
    from importlib import metadata

    out = {}
    for name in ("numpy", "scipy", "control", "eclipse-sumo", "libsumo", "rerun-sdk", "pyarrow"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def _text(report: dict) -> str:
    lines = [f"dobdrive bench: {report['machine']['cpus']} CPUs, load {_load(report['load_before'])} before, "
             f"{_load(report['load_after'])} after; medians of {report['repeat']} interleaved repeats"
             + (" (--quick)" if report["quick"] else "")]
    parts = report["parts"]
    figure_lines = {
        "startup": lambda r: [f"startup  run --host none {r['run_s']:.2f} s, --help {r['help_s']:.2f} s, "
                              f"import numpy, scipy.linalg {r['imports_s']:.2f} s"],
        "setup": lambda r: [(f"setup    table2: SUMO {r['table2_sumo_s']:.2f} s, none {r['table2_none_s']:.2f} s; "
                             f"libsumo alone ({r['floor_loads']} loads, {r['floor_steps']:,} x moveToXY + step) "
                             f"{r['libsumo_floor_s']:.2f} s, {r['libsumo_own_floor_s']:.2f} s with the host's match "
                             f"radius (SUMO / (none + that floor) {r['table2_own_floor_ratio']:.2f}x)")],
        "loop": lambda r: [f"loop     engine {r['engine_steps_per_s'] / 1e3:.0f} k steps/s "
                           f"({r['engine_step_us']:.1f} us/step, the plain-float floor {r['floor_step_us']:.1f} us: "
                           f"{r['engine_floor_ratio']:.2f}x); batch {r['batch_case_steps_per_s'] / 1e6:.1f} M "
                           f"case-steps/s over {r['batch_runs']} runs; the real car: "
                           f"{r['actuator_lag_steps_per_s'] / 1e3:.0f} k steps/s with a lag, "
                           f"{r['actuator_autoware_steps_per_s'] / 1e3:.0f} k with Autoware's actuator and sensors"],
        "batch": lambda r: [f"batch    {r['mc_samples']}-case Monte Carlo {r['mc_s']:.2f} s, one run {r['run_s']:.2f} s"
                            + (f"; 10,000 cases (20,000 runs) {r['mc10000_s']:.2f} s = {r['mc10000_ratio']:.1f} runs"
                               if "mc10000_s" in r else "")],
        "hosted": lambda r: [f"hosted   {r['hosted_step_us']:.0f} us/step hosted, {r['bare_step_us']:.0f} us bare "
                             f"(step + moveToXY), {r['libsumo_calls_step_us']:.0f} us all libsumo calls, "
                             f"{r['python_step_us']:.0f} us the project's Python ({r['vehicles']} vehicles)"],
        "stream": lambda r: [f"stream   SUMO-hosted {r['duration_s']:g} s run: {r['streamed_cpu_s']:.2f} s of CPU streamed "
                             f"live, {r['plain_cpu_s']:.2f} s without ({r['ratio']:.2f}x; wall {r['wall_ratio']:.2f}x); "
                             f"without SUMO {r['none_streamed_cpu_s']:.2f} s vs {r['none_plain_cpu_s']:.2f} s "
                             f"({r['none_ratio']:.1f}x); streaming costs {r['stream_ms_per_sim_s']:.1f} ms of CPU per "
                             f"simulated second; import rerun once {r['import_rerun_s']:.2f} s"],
        "sweep": lambda r: [f"sweep    {r['cases']} cases, engine path, 2 workers: {r['wall_s']:.2f} s"
                            + (f" (worker start {r['worker_start_s']:.2f} s, {r['worker_start_share']:.0%})"
                               if "worker_start_s" in r else "")],
        "soak": lambda r: [f"soak     {r[h + '_scenario']} --host {h}: {r[h + '_duration_s']:g} s peaks at "
                           f"{r[h + '_long_mb']:.0f} MB against {r[h + '_base_mb']:.0f} MB for {r['base_s']:g} s "
                           f"({r[h + '_rss_ratio']:.2f}x; {r[h + '_wall_s']:.0f} s, "
                           f"{r[h + '_steps_per_s'] / 1e3:.1f} k steps/s)"
                           + ({True: "; summary the same bits as with every sample in memory",
                               False: "; summary DIFFERS from the one with every sample in memory"}
                              .get(r.get(h + "_same_summary"), "")) for h in HOSTS],
    }
    for part in PARTS:
        if part in parts and part not in report["errors"]:
            lines.extend(figure_lines[part](parts[part]))
    for part, message in report["errors"].items():
        lines.append(f"{part:8s} failed: {message}")
    if report["checks"]:
        lines.append("")
        lines.append(f"{'figure':24s} {'value':>8s} {'bound':>6s}  ")
        for check in report["checks"]:
            lines.append(f"{check['figure']:24s} {check['value']:8.3g} {check['bound']:6.3g}  "
                         f"{'ok' if check['ok'] else 'OVER'}  {check['what']}")
    return "\n".join(lines)


def _load(values) -> str:
    return " ".join(f"{v:.2f}" for v in values)




def _soak(repeat: int, quick: bool, work: str, progress, full: bool = False) -> dict:
    from dobdrive.scenarios.api import run_case
    from dobdrive.scenarios.config import load_scenario

    dobdrive = _dobdrive()
    short = quick and not full
    lengths = SOAK_QUICK_S if short else SOAK_S[full]
    base_s = 10.0 if short else 60.0
    out = {"full": full, "base_s": base_s}
    for host, scenario in (("none", "paper-ellipse"), ("sumo", "traffic-loop")):
        command = dobdrive + ["run", "--scenario", scenario, "--host", host, "--json", "--no-progress", "--duration-s"]
        minute_mb, minute_s, _ = peak_rss(command + [f"{base_s:g}"], work)
        long_s = lengths[host]
        progress(f"bench soak: {scenario} --host {host} for {long_s:g} s ...")
        long_mb, wall_s, summary = peak_rss(command + [f"{long_s:g}"], work)
        out.update({f"{host}_scenario": scenario, f"{host}_duration_s": long_s, f"{host}_base_mb": minute_mb,
                    f"{host}_long_mb": long_mb, f"{host}_rss_ratio": long_mb / minute_mb, f"{host}_wall_s": wall_s,
                    f"{host}_steps_per_s": summary["steps"] / summary["loop_wall_s"], f"{host}_summary":
                    {key: summary.get(key) for key in SOAK_SUMMARY_KEYS}})
        if long_s <= 3600.0:  # the same run with every sample in memory (an hour at 10 ms: 40 MB of trace)
            reference = run_case(load_scenario(scenario).with_overrides(host=host, duration_s=long_s), trace_tail=None)
            out[f"{host}_same_summary"] = all(reference.summary.get(k) == summary.get(k) for k in SOAK_SUMMARY_KEYS)
    return out


PART_FUNCTIONS = {"startup": _startup, "setup": _setup, "loop": _loop, "batch": _batch, "hosted": _hosted, "stream": _stream,
                  "sweep": _sweep, "soak": _soak}
