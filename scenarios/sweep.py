"""Sweeps over scenario parameters: grid or Monte Carlo, on local processes or a Dask cluster.

A sweep is a list of *cases* (one dict of parameter values each, numbered
``case_id``) times a list of controllers; every (case, controller) pair is one
*run* and one result row.  Cases depend only on the sweep's definition (and the
seed), rows only on their case, so results are the same whatever the number of
workers or the backend.

Local backend: one process per worker (libsumo holds one simulation per
process), started with ``spawn`` so that no worker inherits a libsumo state,
each fed one run at a time over a pipe.  A worker that dies is replaced; its run
is retried once and then written as an error row.  Dask backend: the same runs
are submitted to a ``distributed`` scheduler whose workers have dobdrive
installed.

Results are loss-free: finished rows are written in chunks into
``OUT.parts/`` (each chunk written to a temporary file and renamed), and
consolidated into ``OUT`` (Parquet or CSV, by extension) at the end or on
Ctrl-C.  ``--resume`` reads ``OUT`` and the chunks and runs only the missing
rows; ``OUT.sweep.json`` holds the definition a resume must match.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import shutil
import signal
import sys
import threading
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from dobdrive.agent.choices import BATCH_MODES
from dobdrive.agent.controllers.registry import resolve_controller
from dobdrive.agent.errors import DobdriveError, ScenarioError
from dobdrive.agent.status import DIVERGED, RunStatus
from dobdrive.scenarios.config import Scenario, load_scenario, numeric_fields
from dobdrive.scenarios.files import write_atomically

# Parameters a sweep can vary: every numeric scenario field, plus the crosswind force of every zone.
EXTRA_PARAMETERS = {"wind_n": "crosswind force in every zone of the scenario [N]"}
ALIASES = {"delay_s": "actuator_delay_s", "mu": "friction", "speed": "speed_kmh", "mass": "mass_kg"}
DELAY_FIELDS = ("actuator_delay_s", "sensor_delay_s", "actuator_delay_max_s")
MAX_WORKERS_PER_CORE = 4  # --workers above 4 x the cores is refused
MAX_CASES = 100_000  # cases per sweep (each holds its validated scenario, about 2 kB, and a row per controller)


def max_workers() -> int:
    """The cap on local workers: 4 x the number of cores."""
    return MAX_WORKERS_PER_CORE * (os.cpu_count() or 1)


def sweepable_parameters() -> list[str]:
    """Names a sweep axis may use."""
    return sorted(numeric_fields() + list(EXTRA_PARAMETERS))


def _parameter_name(text: str, field_name: str) -> str:
    name = ALIASES.get(text.strip(), text.strip())
    if name not in sweepable_parameters():
        raise ScenarioError(f"{field_name}: unknown parameter {text!r} (allowed: {', '.join(sweepable_parameters())})")
    return name


def _number(text: str, field_name: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ScenarioError(f"{field_name}: {what} must be a number (got {text!r})") from None
    if not math.isfinite(value):
        raise ScenarioError(f"{field_name}: {what} must be finite (got {text!r})")
    return value


def _split_spec(text: str, field_name: str, form: str) -> tuple[str, list[str]]:
    """``NAME=A:B:...`` -> (checked parameter name, ["A", "B", ...])."""
    if "=" not in text:
        raise ScenarioError(f"{field_name}: expected NAME={form} (got {text!r})")
    name_text, spec = text.split("=", 1)
    return _parameter_name(name_text, field_name), spec.split(":")


def _bounds(parts: list[str], field_name: str, name: str) -> tuple[float, float]:
    low = _number(parts[0], field_name, f"{name} min")
    high = _number(parts[1], field_name, f"{name} max")
    if low > high:
        raise ScenarioError(f"{field_name}: {name} min must be <= max (got {low:g} > {high:g})")
    return low, high


@dataclass(frozen=True)
class Axis:
    """One grid axis: ``points`` values from ``low`` to ``high`` (inclusive, evenly spaced)."""

    name: str
    low: float
    high: float
    points: int

    @staticmethod
    def parse(text: str) -> "Axis":
        """``NAME=MIN:MAX:N`` (N points) or ``NAME=VALUE`` (one point)."""
        name, parts = _split_spec(text, "grid", "MIN:MAX:N")
        if len(parts) == 1:
            value = _number(parts[0], "grid", f"{name} value")
            return Axis(name, value, value, 1)
        if len(parts) != 3:
            raise ScenarioError(f"grid: expected {name}=MIN:MAX:N (got {text!r})")
        low, high = _bounds(parts, "grid", name)
        try:
            points = int(parts[2])
        except ValueError:
            raise ScenarioError(f"grid: {name} point count must be a whole number (got {parts[2]!r})") from None
        if points < 1:
            raise ScenarioError(f"grid: {name} needs at least 1 point (got {points})")
        if points == 1 and low != high:
            raise ScenarioError(f"grid: {name} with 1 point needs min == max (got {low:g}:{high:g})")
        return Axis(name, low, high, points)

    def values(self) -> list[float]:
        if self.points == 1:
            return [self.low]
        return [float(v) for v in np.linspace(self.low, self.high, self.points)]


@dataclass(frozen=True)
class Range:
    """One Monte Carlo parameter, uniform on [low, high]."""

    name: str
    low: float
    high: float

    @staticmethod
    def parse(text: str) -> "Range":
        """``NAME=MIN:MAX``."""
        name, parts = _split_spec(text, "ranges", "MIN:MAX")
        if len(parts) != 2:
            raise ScenarioError(f"ranges: expected {name}=MIN:MAX (got {text!r})")
        return Range(name, *_bounds(parts, "ranges", name))


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep runs: a base scenario, controllers, and a grid or a Monte Carlo design."""

    scenario: str = "paper-ellipse"
    controllers: tuple[str, ...] = ("pd", "pd+dob")
    grid: tuple[Axis, ...] = ()
    ranges: tuple[Range, ...] = ()
    samples: int = 0
    seed: int = 0
    overrides: tuple[tuple[str, object], ...] = ()  # fixed scenario fields (host, plant, ...)
    base_digest: str = field(default="", compare=False)
    controller_options: tuple[tuple[str, object], ...] = ()  # --controller-option KEY=VALUE
    batch: str = "auto"  # the path the rows take (a batched row equals the engine's to 1e-9, not to the bit)

    def __post_init__(self) -> None:
        if not self.controllers:
            raise ScenarioError("controller: at least one controller")
        if self.batch not in BATCH_MODES:
            raise ScenarioError(f"batch: unknown value {self.batch!r} (allowed: {', '.join(BATCH_MODES)})")
        count = math.prod(a.points for a in self.grid) if self.grid else self.samples
        if count > MAX_CASES:  # counted before a single case is built
            what = (" x ".join(f"{a.name} {a.points:,}" for a in self.grid) if self.grid else "--samples")
            raise ScenarioError(f"{'grid' if self.grid else 'samples'}: {count:,} cases ({what}) is more than a sweep "
                                f"may hold, {MAX_CASES:,} cases")
        for name in self.controllers:
            resolve_controller(name)
        if self.grid and (self.ranges or self.samples):
            raise ScenarioError("grid: use either --grid or --samples with --ranges, not both")
        if not self.grid:
            if self.samples < 1:
                raise ScenarioError("samples: give --grid NAME=MIN:MAX:N ... or --samples N (>= 1) with --ranges")
            if not self.ranges:
                raise ScenarioError("ranges: --samples needs --ranges NAME=MIN:MAX ...")
        names = [a.name for a in self.grid] + [r.name for r in self.ranges]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ScenarioError(f"grid: parameter {duplicates[0]!r} given twice")
        if not 0 <= self.seed < 2**63:
            raise ScenarioError(f"seed: must be in [0, 2^63) (got {self.seed})")

    @property
    def parameters(self) -> list[str]:
        """The varied parameters, leading ones first."""
        return [a.name for a in self.grid] or [r.name for r in self.ranges]

    def base(self) -> Scenario:
        base = load_scenario(self.scenario).with_overrides(**dict(self.overrides))
        if self.controller_options:
            options = {**dict(base.controller_options), **dict(self.controller_options)}
            base = base.with_overrides(controller_options=tuple(sorted(options.items())))
        return base

    def cases(self) -> list[dict]:
        """Every case, as {parameter: value}, in ``case_id`` order (reproducible from the seed)."""
        if self.grid:
            return [dict(zip(self.parameters, values)) for values in itertools.product(*(a.values() for a in self.grid))]
        rng = np.random.default_rng(self.seed)
        draws = rng.random((self.samples, len(self.ranges)))
        base = self.base()
        cases = []
        for row in draws:
            case = {}
            for r, u in zip(self.ranges, row):
                value = r.low + (r.high - r.low) * float(u)
                if r.name in DELAY_FIELDS:  # a delay is a whole number of samples
                    value = round(value / base.sample_time_s) * base.sample_time_s
                case[r.name] = value
            cases.append(case)
        return cases

    def as_dict(self) -> dict:
        return {
            "scenario": self.scenario, "controllers": list(self.controllers),
            "grid": [asdict(a) for a in self.grid], "ranges": [asdict(r) for r in self.ranges],
            "samples": self.samples, "seed": self.seed, "overrides": [list(o) for o in self.overrides],
            "base_digest": self.base_digest, "controller_options": [list(o) for o in self.controller_options],
            "batch": self.batch,
        }

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.as_dict(), sort_keys=True).encode()).hexdigest()[:16]


def scenario_digest(scenario: Scenario) -> str:
    """A hash of every field of a resolved scenario (a resume must run the same scenario)."""
    values = {f.name: repr(getattr(scenario, f.name)) for f in fields(scenario)
              if f.name != "path_options" or scenario.path_options}  # (digests from before path options stay)
    return hashlib.sha256(json.dumps(values, sort_keys=True).encode()).hexdigest()[:16]


def case_scenario(base: Scenario, params: dict) -> Scenario:
    """The base scenario with one case's values (validated field by field)."""
    plain = {k: v for k, v in params.items() if k not in EXTRA_PARAMETERS}
    for name in ("traffic_vehicles", "lanes", "ego_lane", "traffic_seed", "delay_seed", "route_lane"):
        if name in plain:
            plain[name] = int(round(plain[name]))
    if "wind_n" in params:  # (no other parameter sets the zones: both go in one validated copy)
        from dataclasses import replace

        if not base.crosswind:
            raise ScenarioError(f"wind_n: scenario {base.name!r} has no crosswind zone to set")
        plain["crosswind"] = tuple(replace(z, force_n=float(params["wind_n"])) for z in base.crosswind)
    return base.with_overrides(**plain)


def validate_cases(spec: SweepSpec, base: Scenario, cases: list[dict]) -> list[Scenario]:
    """Build every case's scenario once, so a bad value fails before anything runs; returns them."""
    from dobdrive.scenarios.batch_sweep import paused_gc

    out = []
    with paused_gc():  # thousands of scenarios that all stay alive: no collector passes over them meanwhile
        for case in cases:
            try:
                out.append(case_scenario(base, case))
            except DobdriveError as exc:
                raise ScenarioError(f"{exc} [in case {json.dumps(case)}]") from None
    return out


def error_row(base: Scenario, case_id: int, controller: str, params: dict, error: str, wall_s=None) -> dict:
    """The row of a run that did not finish: a crash, a dead worker, a lost task."""
    return {"case_id": case_id, "controller": controller, **params, "status": RunStatus.ERROR, "stable": None,
            "rms_lateral_m": None, "max_lateral_m": None, "unstable_at_s": None, "event": None, "error": error,
            "host": base.host, "plant": base.plant, "path": "engine", "wall_s": wall_s}


def summary_row(case_id: int, controller: str, params: dict, summary: dict, path: str, wall_s: float) -> dict:
    """The row of a finished run."""
    return {"case_id": case_id, "controller": controller, **params, "status": summary["status"],
            "stable": summary["stable"], "rms_lateral_m": summary["rms_lateral_m"],
            "max_lateral_m": summary["max_lateral_m"], "unstable_at_s": summary["unstable_at_s"],
            "event": summary["event"], "error": summary.get("error"), "host": summary["host"],
            "plant": summary["plant"], "path": path, "wall_s": wall_s}


def _first_line(exc: BaseException) -> str:
    message = str(exc).splitlines()[0] if str(exc) else ""
    return f"{type(exc).__name__}: {message}"


_SUMO_LOCK = threading.Lock()  # libsumo holds one simulation per process: threads of one worker take turns


def execute(base: Scenario, case_id: int, controller: str, params: dict) -> dict:
    """Run one (case, controller) and return its row; a crash is a row with its error."""
    from dobdrive.scenarios.api import run_case

    started = time.perf_counter()
    try:
        scenario = case_scenario(base, params)
        if scenario.host == "sumo":
            with _SUMO_LOCK:
                summary = run_case(scenario, controller).summary
        else:
            summary = run_case(scenario, controller).summary
    except Exception as exc:  # noqa: BLE001 - a crashing case is a result row, never a lost sweep
        return error_row(base, case_id, controller, params, _first_line(exc), time.perf_counter() - started)
    return summary_row(case_id, controller, params, summary, "engine", time.perf_counter() - started)


# ---------------------------------------------------------------------------
# Storage


def _schema(parameters):
    import pyarrow as pa

    columns = [("case_id", pa.int64()), ("controller", pa.string())]
    columns += [(name, pa.float64()) for name in parameters]
    columns += [("status", pa.string()), ("stable", pa.bool_()), ("rms_lateral_m", pa.float64()),
                ("max_lateral_m", pa.float64()), ("unstable_at_s", pa.float64()), ("event", pa.string()),
                ("error", pa.string()), ("wall_s", pa.float64()), ("host", pa.string()), ("plant", pa.string()),
                ("path", pa.string())]
    return pa.schema(columns)


def _table(rows, parameters):
    import pyarrow as pa

    schema = _schema(parameters)
    return pa.table([pa.array([row.get(field.name) for row in rows], type=field.type) for field in schema],
                    schema=schema)


def read_results(path) -> list[dict]:
    """Rows of a results file (Parquet or CSV by extension)."""
    path = Path(path)
    if path.suffix == ".csv":
        import pyarrow.csv as pacsv

        table = pacsv.read_csv(path, convert_options=pacsv.ConvertOptions(strings_can_be_null=True))
    else:
        import pyarrow.parquet as pq

        table = pq.read_table(path)
    return table.to_pylist()


class ResultStore:
    """Chunked, rename-safe result storage with resume.

    Parameters
    ----------
    out : path
        ``.parquet`` or ``.csv``.
    spec : SweepSpec
    resume, force : bool
        An existing ``out`` (or unconsolidated chunks) needs one of them.
    """

    def __init__(self, out, spec: SweepSpec, parameters, resume: bool = False, force: bool = False) -> None:
        self.out = Path(out)
        if self.out.suffix not in (".parquet", ".csv"):
            raise ScenarioError(f"out: must end in .parquet or .csv (got {str(out)!r})")
        folder = self.out.parent
        if not folder.is_dir():
            raise ScenarioError(f"out: folder {str(folder)!r} does not exist")
        if self.out.is_dir():
            raise ScenarioError(f"out: {str(out)!r} is a folder, not a file")
        self.parts = self.out.with_name(self.out.name + ".parts")
        self.meta = self.out.with_name(self.out.name + ".sweep.json")
        self.parameters = list(parameters)
        self.spec = spec
        self.digest = spec.digest()
        self.rows: list[dict] = []
        self._pending: list[dict] = []
        self._tables: list = []  # the chunks written, as tables (rows of a resumed file are not among them)
        self._chunk = 0
        self._last_flush = time.monotonic()
        exists = self.out.exists() or self.parts.exists()
        if exists and not (resume or force):
            raise ScenarioError(f"out: {str(out)!r} exists (use --resume to finish it or --force to replace it)")
        if resume and exists:
            self._load_existing()
        elif force:
            for path in (self.out, self.meta):
                if path.exists():
                    path.unlink()
            shutil.rmtree(self.parts, ignore_errors=True)
        try:
            self.parts.mkdir(exist_ok=True)
            self._write_meta()
        except OSError as exc:
            raise ScenarioError(f"out: cannot write in {str(folder)!r} ({exc.strerror})") from None
        self._chunk = 1 + max([int(p.stem.split("-")[1]) for p in self.parts.glob("chunk-*.parquet")] or [0])

    def _write_meta(self) -> None:
        text = json.dumps({"digest": self.digest, "sweep": self.spec.as_dict(), "parameters": self.parameters}, indent=1)
        write_atomically(self.meta, lambda tmp: Path(tmp).write_text(text))

    def _load_existing(self) -> None:
        try:
            meta = json.loads(self.meta.read_text())
        except (OSError, ValueError):
            raise ScenarioError(f"resume: {str(self.out)!r} has no readable {self.meta.name}; cannot check it "
                                "belongs to this sweep (use --force to replace it)") from None
        if meta.get("digest") != self.digest:
            raise ScenarioError(f"resume: {str(self.out)!r} was written by a different sweep "
                                "(other scenario, parameters, controllers, grid, ranges, seed or --batch); "
                                "use --force to replace it")
        rows = []
        if self.out.exists():
            rows.extend(read_results(self.out))
        for part in sorted(self.parts.glob("chunk-*.parquet")):
            rows.extend(read_results(part))
        unique = {}
        for row in rows:
            unique[(int(row["case_id"]), row["controller"])] = row
        self.rows = list(unique.values())

    def done(self) -> set[tuple[int, str]]:
        return {(int(r["case_id"]), r["controller"]) for r in self.rows}

    def add(self, row: dict, flush_rows: int = 64, flush_s: float = 2.0) -> None:
        self.rows.append(row)
        self._pending.append(row)
        if len(self._pending) >= flush_rows or time.monotonic() - self._last_flush > flush_s:
            self.flush()

    def extend(self, rows: list[dict]) -> None:
        """Rows that finished together (a batch): one chunk."""
        self.rows.extend(rows)
        self._pending.extend(rows)
        self.flush()

    def flush(self) -> None:
        """Write the pending rows as one chunk (temporary file, then rename)."""
        import pyarrow.parquet as pq

        self._last_flush = time.monotonic()
        if not self._pending:
            return
        table = _table(self._pending, self.parameters)
        write_atomically(self.parts / f"chunk-{self._chunk:06d}.parquet", lambda tmp: pq.write_table(table, tmp))
        self._tables.append(table)
        self._chunk += 1
        self._pending = []

    def consolidate(self) -> None:
        """All rows, sorted by (case_id, controller), into ``out``; the chunks are removed after."""
        self.flush()
        if sum(table.num_rows for table in self._tables) == len(self.rows):  # every row is in a chunk's table
            import pyarrow as pa

            table = pa.concat_tables(self._tables) if self._tables else _table([], self.parameters)
            table = table.sort_by([("case_id", "ascending"), ("controller", "ascending")])
        else:
            rows = sorted(self.rows, key=lambda r: (int(r["case_id"]), r["controller"]))
            table = _table(rows, self.parameters)
        if self.out.suffix == ".csv":
            import pyarrow.csv as pacsv

            write_atomically(self.out, lambda tmp: pacsv.write_csv(table, tmp))
        else:
            import pyarrow.parquet as pq

            write_atomically(self.out, lambda tmp: pq.write_table(table, tmp))
        shutil.rmtree(self.parts, ignore_errors=True)


# ---------------------------------------------------------------------------
# Local process pool


def _worker_main(connection, base: Scenario) -> None:  # pragma: no cover - runs in the worker process
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops the workers
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    sys.stdout = sys.stderr  # a worker's own output (a controller that prints) never mixes into the parent's stdout
    try:
        import dobdrive.scenarios.api  # noqa: F401 - the set-up path's imports, paid once before reporting ready

        connection.send(("ready", os.getpid()))
        while True:
            task = connection.recv()
            if task is None:
                return
            case_id, controller, params = task
            connection.send(("row", execute(base, case_id, controller, params)))
    except (EOFError, BrokenPipeError, ConnectionResetError, OSError):
        return  # the parent went away (Ctrl-C, SIGTERM, a crash): exit quietly, without a traceback


class LocalPool:
    """K worker processes (spawned), one run at a time each; dead workers are replaced."""

    def __init__(self, base: Scenario, workers: int) -> None:
        import multiprocessing as mp

        self.ctx = mp.get_context("spawn")
        self.base = base
        self.workers: list[dict] = []
        for _ in range(workers):
            self._start()

    # One BLAS thread per worker: the workers already fill the cores, and threaded BLAS in every
    # worker made two workers barely faster than one (measured: 1.1x instead of 1.8x on 2 cores).
    SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

    def _start(self) -> dict:
        parent, child = self.ctx.Pipe()
        process = self.ctx.Process(target=_worker_main, args=(child, self.base), daemon=True)
        saved = {key: os.environ.get(key) for key in self.SINGLE_THREAD_ENV}
        for key, value in self.SINGLE_THREAD_ENV.items():
            os.environ.setdefault(key, value)
        # Ctrl-C reaches the whole process group; the parent stops the workers itself.  An ignored
        # SIGINT survives the exec of a spawned child, so a worker never prints a KeyboardInterrupt
        # traceback, not even while it is still importing.
        in_main_thread = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if in_main_thread else None
        try:
            process.start()  # spawn: the child starts with this environment
        finally:
            if in_main_thread:
                signal.signal(signal.SIGINT, previous)
            for key, value in saved.items():
                if value is None:
                    os.environ.pop(key, None)
        child.close()
        worker = {"process": process, "conn": parent, "task": None, "ready": False}
        self.workers.append(worker)
        return worker

    def run(self, tasks, on_row, on_ready=None) -> None:
        """Run ``tasks`` [(case_id, controller, params)], calling ``on_row(row)`` as each finishes."""
        from multiprocessing.connection import wait

        queue = list(tasks)[::-1]
        tries: dict[tuple[int, str], int] = {}
        running = 0
        ready_reported = False

        def feed(worker):
            nonlocal running
            if queue and worker["ready"] and worker["task"] is None:
                task = queue.pop()
                worker["task"] = task
                worker["conn"].send(task)
                running += 1

        while queue or running:
            handles = {}
            for worker in self.workers:
                handles[worker["conn"]] = worker
                handles[worker["process"].sentinel] = worker
            for handle in wait(list(handles)):
                worker = handles[handle]
                if worker not in self.workers:
                    continue
                message = None
                if handle is worker["conn"] or worker["conn"].poll():
                    try:
                        message = worker["conn"].recv()
                    except (EOFError, OSError):
                        message = None
                if message is None:
                    # the worker died: retry its run once in a new worker, then write it as an error row
                    task = worker["task"]
                    self.workers.remove(worker)
                    worker["process"].join(timeout=1)
                    code = worker["process"].exitcode
                    if task is not None:
                        running -= 1
                        key = (task[0], task[1])
                        tries[key] = tries.get(key, 0) + 1
                        if tries[key] >= 2:
                            on_row(error_row(self.base, *task, f"WorkerDied: worker process exited with code {code} twice"))
                        else:
                            queue.append(task)
                    self._start()
                    continue
                kind, payload = message
                if kind == "ready":
                    worker["ready"] = True
                    if on_ready and not ready_reported and all(w["ready"] for w in self.workers):
                        ready_reported = True
                        on_ready()
                elif kind == "row":
                    worker["task"] = None
                    running -= 1
                    on_row(payload)
                feed(worker)

    def close(self) -> None:
        for worker in self.workers:
            try:
                worker["conn"].send(None)
            except (OSError, BrokenPipeError):
                pass
        for worker in self.workers:
            worker["process"].join(timeout=2)
            if worker["process"].is_alive():
                worker["process"].terminate()
                worker["process"].join(timeout=2)
        self.workers = []

    def terminate(self) -> None:
        for worker in self.workers:
            if worker["process"].is_alive():
                worker["process"].terminate()
        for worker in self.workers:
            worker["process"].join(timeout=2)
        self.workers = []


# ---------------------------------------------------------------------------
# Dask backend


def _dask_execute(base: Scenario, case_id: int, controller: str, params: dict) -> dict:  # runs on a worker
    return execute(base, case_id, controller, params)


def connect_cluster(address: str, timeout_s: float = 5.0):
    """A ``distributed.Client`` for ``address``; an unreachable scheduler is a one-line ScenarioError."""
    try:
        from distributed import Client
    except ImportError:
        raise ScenarioError("cluster: Dask is not installed (pip install distributed, or install dobdrive with its [cluster] extra)") from None
    try:
        return Client(address, timeout=f"{timeout_s}s")
    except (OSError, TimeoutError, ValueError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ScenarioError(f"cluster: cannot reach a Dask scheduler at {address!r} ({reason})") from None


def run_on_cluster(client, base: Scenario, tasks, on_row, digest: str) -> None:
    from distributed import as_completed

    futures = {}
    for case_id, controller, params in tasks:
        future = client.submit(_dask_execute, base, case_id, controller, params, pure=False,
                               key=f"dobdrive-{digest}-{case_id}-{controller}-{time.time_ns()}")
        futures[future] = (case_id, controller, params)
    try:
        for future in as_completed(futures):
            case_id, controller, params = futures[future]
            try:
                on_row(future.result())
            except Exception as exc:  # noqa: BLE001 - a killed worker or a lost task is a row with its error
                on_row(error_row(base, case_id, controller, params, _first_line(exc)))
    finally:
        client.cancel([f for f in futures if not f.done()])


# ---------------------------------------------------------------------------
# Orchestration


@dataclass
class SweepOutcome:
    rows: list[dict]
    ran: int
    skipped: int
    wall_s: float
    steady_s: float | None  # from all workers ready to the end
    interrupted: bool
    workers: int
    backend: str
    batched: int = 0  # runs done by the vectorised batch

    @property
    def runs_per_s(self) -> float:
        return self.ran / self.wall_s if self.wall_s > 0 else math.inf

    @property
    def steady_runs_per_s(self) -> float | None:
        if self.steady_s is None or self.steady_s <= 0:
            return None
        return self.ran / self.steady_s


def prepare_networks(base: Scenario, cases: list[dict], progress=None) -> int:
    """With the SUMO host: build every distinct network once, before the workers start (no build races)."""
    if base.host != "sumo":
        return 0
    if base.path_kind == "sumo":
        from dobdrive.sumo_net.imports import scenario_route, scenario_sumocfg

        configs = {}
        for case in cases:
            scenario = case_scenario(base, case)
            configs.setdefault(repr((scenario.traffic_seed, scenario.random_trips_period_s, scenario.crosswind)), scenario)
        for scenario in configs.values():
            scenario_sumocfg(scenario, scenario_route(scenario), progress=progress)
        return len(configs)
    from dobdrive.scenarios.worlds import network_config
    from dobdrive.sumo_net.builder import cached_network

    digests = {}
    for case in cases:
        config = network_config(case_scenario(base, case))
        digests.setdefault(config.digest(), config)
    for config in digests.values():
        cached_network(config, progress=progress)
    return len(digests)


def check_controllers(spec: SweepSpec, base: Scenario) -> None:
    """Import every controller once in this process: one that cannot be imported is one error before the sweep."""
    from dobdrive.agent.controllers.registry import check_explicit_options
    from dobdrive.scenarios.api import controller_class

    loaded = [controller_class(base, name) for name in spec.controllers]
    check_explicit_options(loaded, dict(base.controller_options))


def run_sweep(spec: SweepSpec, store: ResultStore | None = None, workers: int | None = None,
              cluster: str | None = None, progress: bool = True, validated_cases: list[dict] | None = None,
              batch: str | None = None, case_scenarios: list[Scenario] | None = None) -> SweepOutcome:
    """Run every missing (case, controller) of ``spec``; rows go to ``store`` as they finish.

    ``validated_cases``: ``spec.cases()`` already checked with :func:`validate_cases` (the command
    line checks them before it creates the store; ``case_scenarios`` what that check built).  ``batch``: ``auto`` runs the linear
    time-invariant cases as one vectorised batch (:mod:`dobdrive.agent.batch`), ``off`` runs every case by
    the engine.
    """
    base = spec.base()
    if batch is None:
        batch = spec.batch
    elif batch != spec.batch and store is not None:
        raise ScenarioError(f"batch: {batch!r} is not the sweep's own {spec.batch!r} (its record says how rows were made)")
    cases = validated_cases
    if cases is None:
        cases = spec.cases()
        case_scenarios = validate_cases(spec, base, cases)
        check_controllers(spec, base)
    elif case_scenarios is None:
        case_scenarios = validate_cases(spec, base, cases)
    done = store.done() if store else set()
    tasks = [(cid, ctl, case) for cid, case in enumerate(cases) for ctl in spec.controllers if (cid, ctl) not in done]
    rows: list[dict] = list(store.rows) if store else []
    skipped = len(rows)
    if workers is not None and not 1 <= workers <= max_workers():
        raise ScenarioError(f"workers: must be in [1, {max_workers()}] (4 x the {os.cpu_count() or 1} cores; got {workers})")
    workers = workers or os.cpu_count() or 1
    note = (lambda line: print(f"dobdrive: {line}", file=sys.stderr, flush=True)) if progress else None
    bar = None
    if progress and tasks:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), unit="run", file=sys.stderr, dynamic_ncols=True, smoothing=0.1,
                   desc=f"sweep {spec.scenario}")
    started = time.perf_counter()
    ready_at = [None]
    ran = [0]
    batched = 0

    def on_row(row):
        ran[0] += 1
        if store:
            store.add(row)
        else:
            rows.append(row)
        if bar:
            bar.update(1)

    def on_rows(finished):
        ran[0] += len(finished)
        if store:
            store.extend(finished)
        else:
            rows.extend(finished)
        if bar:
            bar.update(len(finished))

    interrupted = False
    backend = "local"
    pool = None
    try:
        if tasks:
            prepare_networks(base, cases, progress=note)
        if cluster:
            backend = "dask"
            client = connect_cluster(cluster)
            try:
                workers = len(client.scheduler_info().get("workers", {})) or workers
                ready_at[0] = time.perf_counter()
                run_on_cluster(client, base, tasks, on_row, spec.digest())
            finally:
                client.close()
        elif tasks:
            if batch == "auto":
                from dobdrive.scenarios.batch_sweep import run_batchable

                tasks = run_batchable(case_scenarios, tasks, on_rows, summary_row)
                batched = ran[0]
            if tasks:
                workers = min(workers, len(tasks))
                pool = LocalPool(base, workers)
                pool.run(tasks, on_row, on_ready=lambda: ready_at.__setitem__(0, time.perf_counter()))
                pool.close()
            else:
                workers = 0  # everything ran in the batch, in this process
    except KeyboardInterrupt:
        interrupted = True
        if pool:
            pool.terminate()
    finally:
        if bar:
            bar.close()
        if store:
            store.consolidate()
    end = time.perf_counter()
    final_rows = store.rows if store else rows
    return SweepOutcome(sorted(final_rows, key=lambda r: (int(r["case_id"]), r["controller"])), ran[0], skipped,
                        end - started, (end - ready_at[0]) if ready_at[0] else None, interrupted, workers, backend,
                        batched)


# ---------------------------------------------------------------------------
# Summaries


def worst_cases(rows, controllers) -> dict:
    """Per controller: the stable row with the largest RMS, and the unstable and failed rows."""
    out = {}
    for name in controllers:
        mine = [r for r in rows if r["controller"] == name]
        stable = [r for r in mine if r["stable"] and r.get("rms_lateral_m") is not None]
        out[name] = {
            "runs": len(mine),
            "worst": max(stable, key=lambda r: r["rms_lateral_m"]) if stable else None,
            "unstable": [r for r in mine if r.get("status") in DIVERGED],
            "errors": [r for r in mine if r.get("status") in (RunStatus.ERROR, RunStatus.CONTROLLER_ERROR)],
        }
    return out


def dob_ratio_check(rows, limit: float = 0.55) -> dict | None:
    """PD+DOB / PD RMS at every case where PD is stable (the paper's claim: <= ``limit``)."""
    pd = {r["case_id"]: r for r in rows if r["controller"] == "pd"}
    dob = {r["case_id"]: r for r in rows if r["controller"] == "pd+dob"}
    if not pd or not dob:
        return None
    ratios, exceptions = [], []
    for cid, pd_row in pd.items():
        if not (pd_row["stable"] and pd_row.get("rms_lateral_m")) or cid not in dob:
            continue
        dob_row = dob[cid]
        if not dob_row["stable"] or dob_row.get("rms_lateral_m") is None:
            exceptions.append({"case_id": cid, "ratio": None, "reason": "PD+DOB unstable where PD is stable"})
            continue
        ratio = dob_row["rms_lateral_m"] / pd_row["rms_lateral_m"]
        ratios.append((ratio, cid))
        if ratio > limit:
            exceptions.append({"case_id": cid, "ratio": ratio, "reason": f"ratio above {limit:g}"})
    if not ratios:
        return {"cases": 0, "max_ratio": None, "exceptions": exceptions, "limit": limit}
    worst_ratio, worst_id = max(ratios)
    return {"cases": len(ratios), "max_ratio": worst_ratio, "max_ratio_case": worst_id,
            "min_ratio": min(ratios)[0], "exceptions": exceptions, "limit": limit}


# ---------------------------------------------------------------------------
# The command


def sweep_spec_from_args(args, options: dict) -> SweepSpec:
    """The :class:`SweepSpec` of ``dobdrive sweep`` arguments."""
    from dataclasses import replace

    if args.resume and args.force:
        raise ScenarioError("resume: --resume and --force exclude each other")
    if (args.resume or args.force) and not args.out:
        raise ScenarioError("out: --resume and --force need --out FILE")
    if args.workers is not None and args.workers > max_workers():
        raise ScenarioError(f"workers: must be in [1, {max_workers()}] (4 x the {os.cpu_count() or 1} cores; "
                            f"got {args.workers})")
    grid = tuple(Axis.parse(text) for text in (args.grid or ()))
    ranges = tuple(Range.parse(text) for text in (args.ranges or ()))
    from dobdrive.scenarios.config import nested_overrides, route_overrides

    overrides = {"params": args.params, "pd_form": args.pd_form, "kp": args.kp, "kd": args.kd,
                 "discretization": args.discretization, "duration_s": args.duration_s, "host": args.host,
                 "plant": args.plant, **route_overrides(args)}
    for section in ("actuator", "sensors"):  # the real car's parts (a preset's words as a tuple: hashable, recorded)
        if getattr(args, section, None):
            overrides.update({k: tuple(v) if isinstance(v, list) else v
                              for k, v in nested_overrides(section, getattr(args, section)).items()})
    overrides = tuple(sorted((k, v) for k, v in overrides.items() if v is not None))
    controllers = tuple(dict.fromkeys(args.controller))
    # the path every row takes is part of the sweep: a Dask cluster runs every case on the engine
    spec = SweepSpec(args.scenario, controllers, grid, ranges, args.samples, args.seed, overrides,
                     controller_options=tuple(sorted(options.items())), batch="off" if args.cluster else args.batch)
    return replace(spec, base_digest=scenario_digest(spec.base()))


def _fmt(value) -> str:
    from dobdrive.scenarios.api import fmt_m

    return fmt_m(value)


def run_sweep_command(args, options: dict) -> int:
    """``dobdrive sweep``: validate everything, run, write, summarise; 130 when interrupted."""
    from dobdrive.scenarios.files import check_writable

    spec = sweep_spec_from_args(args, options)
    plot_path = check_writable(args.plot, "plot", suffixes=(".png",)) if args.plot else None
    cases = spec.cases()
    base = spec.base()
    case_scenarios = validate_cases(spec, base, cases)
    check_controllers(spec, base)
    store = None
    if args.out:
        check_writable(args.out, "out", suffixes=(".parquet", ".csv"))
    if args.cluster:
        connect_cluster(args.cluster).close()  # fail early, before anything is written, if it is unreachable
    if args.out:
        store = ResultStore(args.out, spec, spec.parameters, resume=args.resume, force=args.force)
    from dobdrive.scenarios.progress import stdout_to_stderr

    with stdout_to_stderr(args.json):  # what a controller prints must not break the JSON on stdout
        outcome = run_sweep(spec, store, workers=args.workers, cluster=args.cluster, progress=not args.no_progress,
                            validated_cases=cases, batch=spec.batch, case_scenarios=case_scenarios)
    rows = outcome.rows
    worst = worst_cases(rows, spec.controllers)
    ratio = dob_ratio_check(rows)
    if plot_path and rows:
        from dobdrive.scenarios.figures import sweep_figure

        sweep_figure(rows, spec, plot_path)
    summary = {
        "cases": len(cases), "controllers": list(spec.controllers), "runs_total": len(cases) * len(spec.controllers),
        "ran": outcome.ran, "resumed_rows": outcome.skipped, "rows": len(rows), "interrupted": outcome.interrupted,
        "backend": outcome.backend, "workers": outcome.workers, "batched_runs": outcome.batched,
        "wall_s": outcome.wall_s, "runs_per_s": outcome.runs_per_s, "steady_runs_per_s": outcome.steady_runs_per_s,
        "worst": {name: w["worst"] for name, w in worst.items()},
        "unstable": {name: len(w["unstable"]) for name, w in worst.items()},
        "errors": {name: len(w["errors"]) for name, w in worst.items()},
        "dob_ratio": ratio, "out": str(store.out) if store else None,
        "plot": str(plot_path) if plot_path else None,
    }
    if args.json:
        if not store:
            summary["results"] = rows
        print(json.dumps(summary))
    else:
        if args.cluster:
            where = f"the Dask cluster at {args.cluster} ({outcome.workers} workers)"
        else:
            if outcome.workers:
                where = f"{outcome.workers} local worker process(es)"
                if outcome.batched:
                    where += f", {outcome.batched} runs as one vectorised batch in this process"
            else:
                where = "this process, as one vectorised batch"
        steady = f" ({outcome.steady_runs_per_s:.1f} runs/s once the workers were up)" if outcome.steady_runs_per_s else ""
        print(f"sweep {base.name}: {len(cases)} cases x {len(spec.controllers)} controllers; ran {outcome.ran}"
              + (f", {outcome.skipped} already done" if outcome.skipped else "")
              + f" in {outcome.wall_s:.3g} s on {where}: {outcome.runs_per_s:.4g} runs/s{steady}")
        for name, w in worst.items():
            row = w["worst"]
            if row:
                at = ", ".join(f"{p}={row[p]:g}" for p in spec.parameters)
                print(f"  {name:<8} worst RMS {_fmt(row['rms_lateral_m'])} (max {_fmt(row['max_lateral_m'])}) at {at}; "
                      f"{len(w['unstable'])} unstable, {len(w['errors'])} failed of {w['runs']}")
            else:
                print(f"  {name:<8} no stable run; {len(w['unstable'])} unstable, {len(w['errors'])} failed of {w['runs']}")
            for bad in (w["unstable"] + w["errors"])[:3]:
                at = ", ".join(f"{p}={bad[p]:g}" for p in spec.parameters)
                print(f"           {bad.get('error') or bad.get('event') or bad.get('status')} at {at}")
        if ratio:
            if ratio["max_ratio"] is None:
                print("  PD+DOB / PD: PD is stable at no case; the paper's claim cannot be checked")
            else:
                verdict = "holds" if not ratio["exceptions"] else f"does NOT hold at {len(ratio['exceptions'])} case(s)"
                print(f"  PD+DOB / PD: {ratio['min_ratio']:.2f}-{ratio['max_ratio']:.2f} over the {ratio['cases']} cases where "
                      f"PD is stable (paper's claim <= {ratio['limit']:g} {verdict})")
        if store:
            print(f"  results: {store.out} ({len(rows)} rows)")
        if plot_path:
            print(f"  plot: {plot_path}")
    if outcome.interrupted:
        print(f"dobdrive: interrupted: {len(rows)} finished rows kept"
              + (f" in {store.out}; run again with --resume to finish" if store else ""), file=sys.stderr)
        return 130
    return 0
