"""What a sweep runs: its axes (a grid's :class:`Axis`, a Monte Carlo :class:`Range`), its :class:`SweepSpec`,
its cases.

A sweep is a list of *cases* (one dict of parameter values each, numbered
``case_id``) times a list of controllers.  Cases depend only on the sweep's
definition (and the seed): :meth:`SweepSpec.cases` lists them, :func:`case_scenario`
makes one case's scenario, :func:`validate_cases` builds them all before anything runs.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from dobdrive.agent.choices import BATCH_MODES
from dobdrive.agent.controllers.registry import resolve_controller
from dobdrive.agent.errors import DobdriveError, ScenarioError
from dobdrive.agent.validation import number
from dobdrive.scenarios.config import Scenario, load_scenario, numeric_fields

__all__ = ["EXTRA_PARAMETERS", "ALIASES", "DELAY_FIELDS", "MAX_WORKERS_PER_CORE", "MAX_CASES", "WHOLE_NUMBER_FIELDS",
           "max_workers", "sweepable_parameters", "Axis", "Range", "SweepSpec", "scenario_digest", "case_scenario",
           "validate_cases"]

# Parameters a sweep can vary: every numeric scenario field, plus the crosswind force of every zone.
EXTRA_PARAMETERS = {"wind_n": "crosswind force in every zone of the scenario [N]"}
ALIASES = {"delay_s": "actuator_delay_s", "mu": "friction", "speed": "speed_kmh", "mass": "mass_kg"}
DELAY_FIELDS = ("actuator_delay_s", "sensor_delay_s", "actuator_delay_max_s")
MAX_WORKERS_PER_CORE = 4  # --workers above 4 x the cores is refused
MAX_CASES = 100_000  # cases per sweep (each holds its validated scenario, about 2 kB, and a row per controller)
# scenario fields that hold whole numbers: a swept value is rounded to one
WHOLE_NUMBER_FIELDS = ("traffic_vehicles", "lanes", "ego_lane", "traffic_seed", "delay_seed", "route_lane")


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
    """One number of an axis as the user wrote it (``50`` of ``speed_kmh=50:90:5``), finite.

    Text that is no number is refused by :func:`dobdrive.agent.validation.number`, in its words
    (``grid: speed_kmh min: must be a number (got 'x')``).
    """
    label = f"{field_name}: {what}"
    try:
        value = float(text)
    except ValueError:
        value = text  # not a number: the shared check says so
    value = number(label, value, ScenarioError)
    if not math.isfinite(value):
        raise ScenarioError(f"{label} must be finite (got {text!r})")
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


def _point_count(text: str, name: str, low: float, high: float) -> int:
    """The ``N`` of ``NAME=MIN:MAX:N``: a whole number >= 1 (1 only with MIN == MAX)."""
    try:
        points = int(text)
    except ValueError:
        raise ScenarioError(f"grid: {name} point count must be a whole number (got {text!r})") from None
    if points < 1:
        raise ScenarioError(f"grid: {name} needs at least 1 point (got {points})")
    if points == 1 and low != high:
        raise ScenarioError(f"grid: {name} with 1 point needs min == max (got {low:g}:{high:g})")
    return points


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
        return Axis(name, low, high, _point_count(parts[2], name, low, high))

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
        self._check_case_count()
        for name in self.controllers:
            resolve_controller(name)
        self._check_design()
        if not 0 <= self.seed < 2**63:
            raise ScenarioError(f"seed: must be in [0, 2^63) (got {self.seed})")

    def _check_case_count(self) -> None:
        """At most :data:`MAX_CASES` cases, counted before a single case is built."""
        count = math.prod(a.points for a in self.grid) if self.grid else self.samples
        if count > MAX_CASES:
            what = (" x ".join(f"{a.name} {a.points:,}" for a in self.grid) if self.grid else "--samples")
            raise ScenarioError(f"{'grid' if self.grid else 'samples'}: {count:,} cases ({what}) is more than a sweep "
                                f"may hold, {MAX_CASES:,} cases")

    def _check_design(self) -> None:
        """A grid, or samples with ranges (not both); no parameter given twice."""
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
    for name in WHOLE_NUMBER_FIELDS:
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
    from dobdrive.scenarios.sweep.batch import paused_gc

    out = []
    with paused_gc():  # thousands of scenarios that all stay alive: no collector passes over them meanwhile
        for case in cases:
            try:
                out.append(case_scenario(base, case))
            except DobdriveError as exc:
                raise ScenarioError(f"{exc} [in case {json.dumps(case)}]") from None
    return out
