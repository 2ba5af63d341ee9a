"""Vehicle parameter sets and the parametric uncertainty box (paper Table I, Fig. 3).

Two parameter sets are shipped (see ``docs/paper-notes.md`` section 2):

``table1``
    Table I exactly as printed (c_f = 195,000 N/rad, c_r = 50,000 N/rad).  This
    single-track model is oversteering and open-loop unstable above ~54 km/h.
``eq21``
    The set behind the paper's published nominal plant eq. (21):
    c_f = 190,000 N/rad and c_r = 500,000 N/rad, everything else as Table I.
    This is the default for simulations.

Your own car: :func:`load_params` takes a shipped name, a path to a TOML file
whose keys are the fields of :class:`VehicleParams`, or a mapping with them;
every field is checked (a missing, negative or unknown field raises
:class:`dobdrive.agent.errors.ParamsError` naming it).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields, replace
from pathlib import Path

from dobdrive.agent.errors import ParamsError, given
from dobdrive.agent.validation import Field

__all__ = [
    "MIN_SPEED_KMH",
    "MIN_MASS_KG",
    "MIN_FRICTION",
    "MIN_YAW_INERTIA_KGM2",
    "MIN_AXLE_DISTANCE_M",
    "KMH_PER_MPS",
    "MPS_PER_KMH",
    "GRAVITY_MPS2",
    "VehicleParams",
    "TABLE1",
    "EQ21",
    "PARAM_SETS",
    "load_params",
    "params_from_mapping",
    "PARAMS_SCHEMA",
    "OperatingPoint",
    "UncertaintyBox",
    "PAPER_BOX",
    "NOMINAL_POINT",
    "PAPER_TABLE2_RMS_M",
]

KMH_PER_MPS = 3.6
MPS_PER_KMH = 1.0 / KMH_PER_MPS
GRAVITY_MPS2 = 9.81

# Physical minimums (the scenario's speed, mass and friction and a parameter set's fields): below them the
# single-track model is no car (a 1e-100 kg car follows any road perfectly; at 1e-300 km/h m V^2 underflows).
MIN_SPEED_KMH = 1.0  # the lateral model at walking pace and below is not what this simulator is for [km/h]
MIN_MASS_KG = 100.0  # a go-kart with its driver [kg]
MIN_FRICTION = 0.05  # wet ice [-]
MIN_YAW_INERTIA_KGM2 = 10.0  # a 100 kg vehicle with a 0.3 m radius of gyration [kg m^2]
MIN_AXLE_DISTANCE_M = 0.1  # CG to an axle [m]


@dataclass(frozen=True)
class VehicleParams:
    """Single-track model parameters (paper Table I, eq. 1-3).

    The uncertain quantities (speed V, virtual mass m~ = m / mu) are not part of
    the parameter set; they are passed to the model per case.
    """

    name: str
    yaw_inertia_kgm2: float  # J [kg m^2], held constant over the uncertainty box
    cornering_stiffness_front_npr: float  # c_f [N/rad], front axle
    cornering_stiffness_rear_npr: float  # c_r [N/rad], rear axle
    cg_to_front_axle_m: float  # l_f [m]
    cg_to_rear_axle_m: float  # l_r [m]
    preview_distance_m: float  # l_s [m], where the lateral deviation y is measured (eq. 1)
    nominal_mass_kg: float  # m [kg], the controllers' nominal mass
    nominal_speed_kmh: float  # V [km/h], the controllers' nominal speed
    nominal_friction: float  # mu [-]

    @property
    def wheelbase_m(self) -> float:
        """Distance between the axles l_f + l_r [m]."""
        return self.cg_to_front_axle_m + self.cg_to_rear_axle_m

    def understeer_gradient(self, virtual_mass_kg: float | None = None) -> float:
        """Understeer gradient K [rad / (m/s^2)] of the linear single-track model.

        ``delta_ss = L rho + K a_y`` with ``K = (m~ / L) (l_r / c_f - l_f / c_r)``;
        K > 0 understeers, K < 0 oversteers.  ``virtual_mass_kg`` defaults to the
        nominal m / mu.
        """
        mass = self.nominal_mass_kg / self.nominal_friction if virtual_mass_kg is None else virtual_mass_kg
        return mass / self.wheelbase_m * (
            self.cg_to_rear_axle_m / self.cornering_stiffness_front_npr
            - self.cg_to_front_axle_m / self.cornering_stiffness_rear_npr
        )

    def limit_speed_mps(self, virtual_mass_kg: float | None = None) -> float:
        """sqrt(L / |K|) [m/s]: the critical speed (oversteer; open-loop unstable above it)
        or the characteristic speed (understeer; the yaw-rate gain peaks there); inf for K = 0."""
        gradient = self.understeer_gradient(virtual_mass_kg)
        return math.inf if gradient == 0.0 else math.sqrt(self.wheelbase_m / abs(gradient))

    def yaw_rate_gain(self, speed_mps: float, virtual_mass_kg: float | None = None) -> float:
        """Steady-state yaw-rate gain r / delta_f = V / (L + K V^2) [1/s]; inf at the critical speed."""
        den = self.wheelbase_m + self.understeer_gradient(virtual_mass_kg) * speed_mps**2
        return math.inf if den == 0.0 else speed_mps / den

    def as_dict(self) -> dict:
        """The fields, as a TOML parameter file holds them."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


TABLE1 = VehicleParams(
    name="table1",
    yaw_inertia_kgm2=3728.0,
    cornering_stiffness_front_npr=195_000.0,
    cornering_stiffness_rear_npr=50_000.0,
    cg_to_front_axle_m=1.3008,
    cg_to_rear_axle_m=1.5453,
    preview_distance_m=2.0,
    nominal_mass_kg=2000.0,
    nominal_speed_kmh=60.0,
    nominal_friction=1.0,
)

EQ21 = replace(
    TABLE1,
    name="eq21",
    cornering_stiffness_front_npr=190_000.0,  # the set behind eq. 21 (docs/paper-notes.md s. 2)
    cornering_stiffness_rear_npr=500_000.0,
)

PARAM_SETS: dict[str, VehicleParams] = {"eq21": EQ21, "table1": TABLE1}

# A parameter file's fields (a TOML file, or ``[vehicle.params]`` in a scenario), every one required
PARAMS_SCHEMA = (
    Field("yaw_inertia_kgm2", "float", MIN_YAW_INERTIA_KGM2, 1e6, unit="kg m^2", help="J, the yaw inertia"),
    Field("cornering_stiffness_front_npr", "float", 0.0, 1e7, low_open=True, unit="N/rad",
          help="c_f, the front axle's cornering stiffness"),
    Field("cornering_stiffness_rear_npr", "float", 0.0, 1e7, low_open=True, unit="N/rad",
          help="c_r, the rear axle's cornering stiffness"),
    Field("cg_to_front_axle_m", "float", MIN_AXLE_DISTANCE_M, 20.0, unit="m", help="l_f, CG to the front axle"),
    Field("cg_to_rear_axle_m", "float", MIN_AXLE_DISTANCE_M, 20.0, unit="m", help="l_r, CG to the rear axle"),
    Field("preview_distance_m", "float", 0.0, 100.0, unit="m", help="l_s, where y is measured (eq. 1)"),
    Field("nominal_mass_kg", "float", MIN_MASS_KG, 1e5, unit="kg", help="m, the controllers' nominal mass"),
    Field("nominal_speed_kmh", "float", MIN_SPEED_KMH, 300.0, unit="km/h", help="V, the controllers' nominal speed"),
    Field("nominal_friction", "float", MIN_FRICTION, 2.0, help="mu"),
)


def params_from_mapping(data, prefix: str = "params.", name: str | None = None) -> VehicleParams:
    """A checked :class:`VehicleParams` from a mapping of its fields.

    ``name`` is used when the mapping has none.  Raises :class:`ParamsError`
    (``<prefix><field>: ...``) for a missing, non-numeric, out-of-range or unknown field.
    """
    if not isinstance(data, dict):
        raise ParamsError(f"{prefix.rstrip('.: ')}: must be a table of the parameter set's fields")
    allowed = [f.name for f in fields(VehicleParams)]
    for key in data:
        if key not in allowed:
            raise ParamsError(f"{prefix}{key}: unknown key (allowed: {', '.join(allowed)})")
    values = {}
    label = data.get("name", name)
    if not isinstance(label, str) or not label.strip():
        raise ParamsError(f"{prefix}name: must be a non-empty string")
    values["name"] = label.strip()
    for field in PARAMS_SCHEMA:
        if field.name not in data:
            raise ParamsError(f"{prefix}{field.name}: missing ({field.unit or 'dimensionless'})")
        values[field.name] = field.check(data[field.name], prefix + field.name, ParamsError, given)
    return VehicleParams(**values)


def load_params(spec, base_dir: Path | None = None) -> VehicleParams:
    """A parameter set from a shipped name, a TOML file path, a mapping, or a :class:`VehicleParams`.

    A relative path is taken relative to ``base_dir`` (the scenario file's
    folder) when given.  Raises :class:`ParamsError` naming the file or field.
    """
    if isinstance(spec, VehicleParams):
        return spec
    if isinstance(spec, dict):
        return params_from_mapping(spec, "vehicle.params.", name="custom")
    if not isinstance(spec, (str, Path)) or not str(spec).strip():
        raise ParamsError(f"params: must be {', '.join(sorted(PARAM_SETS))}, a .toml path or a table (got {spec!r})")
    text = str(spec)
    if text in PARAM_SETS:
        return PARAM_SETS[text]
    path = Path(text)
    if base_dir is not None and not path.is_absolute():
        path = base_dir / path
    if not (text.endswith(".toml") or path.is_file()):
        raise ParamsError(f"params: unknown parameter set {text!r} (allowed: {', '.join(sorted(PARAM_SETS))}, "
                          "or a .toml parameter file)")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ParamsError(f"params: cannot read {text}: {exc.strerror}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ParamsError(f"params: {text} is not a text file (a TOML parameter file is UTF-8 text)") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParamsError(f"params: malformed TOML in {text}: {exc}") from None
    return params_from_mapping(data, prefix=f"params file {path.name}: ", name=path.stem)


@dataclass(frozen=True)
class OperatingPoint:
    """One point of the uncertainty box: speed and virtual mass."""

    name: str
    speed_kmh: float  # V [km/h]
    mass_kg: float  # virtual mass m~ = m / mu [kg]


@dataclass(frozen=True)
class UncertaintyBox:
    """Parametric uncertainty box of Fig. 3: V x m~ rectangle."""

    speed_min_kmh: float = 50.0
    speed_max_kmh: float = 90.0
    mass_min_kg: float = 1600.0
    mass_max_kg: float = 3200.0

    def corners(self) -> tuple[OperatingPoint, ...]:
        """The four vertices a-d, in the column order of the paper's Table II.

        a = (V_min, m_min), b = (V_min, m_max), c = (V_max, m_min), d = (V_max, m_max).
        """
        return (
            OperatingPoint("a", self.speed_min_kmh, self.mass_min_kg),
            OperatingPoint("b", self.speed_min_kmh, self.mass_max_kg),
            OperatingPoint("c", self.speed_max_kmh, self.mass_min_kg),
            OperatingPoint("d", self.speed_max_kmh, self.mass_max_kg),
        )

    def corner(self, name: str) -> OperatingPoint:
        """The vertex called ``name`` (one of ``a``, ``b``, ``c``, ``d``)."""
        for point in self.corners():
            if point.name == name:
                return point
        raise ParamsError(f"corner: unknown corner {name!r} (allowed: a, b, c, d)")


PAPER_BOX = UncertaintyBox()
NOMINAL_POINT = OperatingPoint("nominal", 60.0, 2000.0)

# The paper's Table II (RMS lateral deviation [m]) keyed by (speed_kmh, mass_kg): (PD, PD+DOB).
PAPER_TABLE2_RMS_M: dict[tuple[float, float], tuple[float, float]] = {
    (50.0, 1600.0): (0.0384, 0.0196),
    (50.0, 3200.0): (0.0451, 0.0230),
    (90.0, 1600.0): (0.0525, 0.0268),
    (90.0, 3200.0): (0.0739, 0.0377),
}
