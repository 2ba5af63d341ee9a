"""Vehicle parameter sets and the parametric uncertainty box (paper Table I, Fig. 3).

Two parameter sets are shipped (see ``NOTES.md`` section 2 and the README):

``table1``
    Table I exactly as printed (c_f = 195,000 N/rad, c_r = 50,000 N/rad).  This
    single-track model is oversteering and open-loop unstable above ~54 km/h.
``eq21``
    The set behind the paper's published nominal plant eq. (21):
    c_f = 190,000 N/rad and c_r = 500,000 N/rad, everything else as Table I.
    This is the default for simulations.
"""

from __future__ import annotations

from dataclasses import dataclass, replace


KMH_PER_MPS = 3.6


@dataclass(frozen=True)
class VehicleParams:
    """Single-track model parameters (paper Table I, eq. 1-3).

    The uncertain quantities (speed V, virtual mass m~ = m / mu) are not part of
    the parameter set; they are passed to the model per case.
    """

    name: str
    yaw_inertia_kgm2: float  # J [kg m^2], held constant over the uncertainty box
    cornering_stiffness_front_npr: float  # c_f [N/rad]
    cornering_stiffness_rear_npr: float  # c_r [N/rad]
    cg_to_front_axle_m: float  # l_f [m]
    cg_to_rear_axle_m: float  # l_r [m]
    preview_distance_m: float  # l_s [m]
    nominal_mass_kg: float  # m [kg]
    nominal_speed_kmh: float  # V [km/h]
    nominal_friction: float  # mu [-]

    @property
    def wheelbase_m(self) -> float:
        """Distance between the axles l_f + l_r [m]."""
        return self.cg_to_front_axle_m + self.cg_to_rear_axle_m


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
    cornering_stiffness_front_npr=190_000.0,  # the set behind eq. 21 (NOTES.md s. 2)
    cornering_stiffness_rear_npr=500_000.0,
)

PARAM_SETS: dict[str, VehicleParams] = {"eq21": EQ21, "table1": TABLE1}
DEFAULT_PARAM_SET = "eq21"


def get_param_set(name: str) -> VehicleParams:
    """Return the parameter set called ``name`` (``eq21`` or ``table1``).

    Raises
    ------
    ValueError
        If the name is unknown; the message lists the allowed names.
    """
    try:
        return PARAM_SETS[name]
    except KeyError:
        allowed = ", ".join(sorted(PARAM_SETS))
        raise ValueError(f"params: unknown parameter set {name!r} (allowed: {allowed})") from None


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
        raise ValueError(f"corner: unknown corner {name!r} (allowed: a, b, c, d)")


PAPER_BOX = UncertaintyBox()
NOMINAL_POINT = OperatingPoint("nominal", 60.0, 2000.0)

# The paper's Table II (RMS lateral deviation [m]) keyed by (speed_kmh, mass_kg).
PAPER_TABLE2_RMS_M: dict[tuple[float, float], tuple[float, float]] = {
    (50.0, 1600.0): (0.0384, 0.0196),
    (50.0, 3200.0): (0.0451, 0.0230),
    (90.0, 1600.0): (0.0525, 0.0268),
    (90.0, 3200.0): (0.0739, 0.0377),
}
