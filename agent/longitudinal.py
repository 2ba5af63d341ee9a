"""The ego's longitudinal speed: constant, or an ACC on the leader.

The lateral study holds the speed constant without traffic.  In traffic the
ego follows its leader either with SUMO's own car-following model for its vType
(the default of the SUMO host, see :mod:`dobdrive.agent.sumo_host`) or with the
intelligent driver model below (``longitudinal = "idm"``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["IDM", "idm_acceleration"]


@dataclass(frozen=True)
class IDM:
    """Intelligent driver model parameters (Treiber, Hennecke, Helbing 2000)."""

    time_gap_s: float = 1.5  # T [s]
    min_gap_m: float = 4.0  # s0 [m]
    accel_mps2: float = 1.5  # a [m/s^2]
    decel_mps2: float = 2.0  # b [m/s^2], comfortable deceleration
    exponent: float = 4.0  # delta [-]


def idm_acceleration(speed_mps: float, set_speed_mps: float, gap_m: float | None, leader_speed_mps: float,
                     model: IDM = IDM()) -> float:
    """IDM acceleration [m/s^2]; ``gap_m`` None: free road."""
    a, b = model.accel_mps2, model.decel_mps2
    free = 1.0 - (speed_mps / set_speed_mps) ** model.exponent
    if gap_m is None:
        return a * free
    desired = model.min_gap_m + speed_mps * model.time_gap_s + speed_mps * (speed_mps - leader_speed_mps) / (
        2.0 * math.sqrt(a * b))
    return a * (free - (max(desired, 0.0) / max(gap_m, 0.1)) ** 2)
