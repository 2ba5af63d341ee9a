"""``dobdrive params show``: a parameter set and what follows from it (understeer, limit speed, yaw-rate gain)."""

from __future__ import annotations

from dobdrive.agent.params import MPS_PER_KMH, load_params

__all__ = ["describe_params"]

_UNITS = {
    "yaw_inertia_kgm2": "kg m^2", "cornering_stiffness_front_npr": "N/rad", "cornering_stiffness_rear_npr": "N/rad",
    "cg_to_front_axle_m": "m", "cg_to_rear_axle_m": "m", "preview_distance_m": "m", "nominal_mass_kg": "kg",
    "nominal_speed_kmh": "km/h", "nominal_friction": "",
}


def describe_params(name_or_file: str, speed_kmh: float | None = None) -> tuple[str, dict]:
    """(text for humans, JSON data) about a parameter set.

    The understeer gradient K = (m~ / L) (l_r / c_f - l_f / c_r) [rad/(m/s^2)] at the
    nominal m~ = m / mu; K < 0 oversteers, with the critical speed sqrt(L / -K)
    above which the car is open-loop unstable; K > 0 understeers, with the
    characteristic speed sqrt(L / K) where the yaw-rate gain peaks; the
    steady-state yaw-rate gain r / delta_f = V / (L + K V^2).
    """
    params = load_params(name_or_file)
    speed_kmh = params.nominal_speed_kmh if speed_kmh is None else speed_kmh
    speed = speed_kmh * MPS_PER_KMH
    gradient = params.understeer_gradient()
    limit = params.limit_speed_mps()
    kind = "understeer" if gradient > 0 else "oversteer" if gradient < 0 else "neutral"
    data = {
        **params.as_dict(),
        "wheelbase_m": params.wheelbase_m,
        "understeer_gradient_rad_per_mps2": gradient,
        "steer": kind,
        "critical_speed_kmh": limit / MPS_PER_KMH if gradient < 0 else None,
        "characteristic_speed_kmh": limit / MPS_PER_KMH if gradient > 0 else None,
        "yaw_rate_gain_speed_kmh": speed_kmh,
        "yaw_rate_gain_1ps": params.yaw_rate_gain(speed),
    }
    lines = [f"parameter set {params.name}"]
    for key, unit in _UNITS.items():
        lines.append(f"  {key:<32} {getattr(params, key):>12g} {unit}")
    lines.append(f"  {'wheelbase L':<32} {params.wheelbase_m:>12g} m")
    lines.append(f"  understeer gradient K = {gradient:.4g} rad/(m/s^2) at m~ = {params.nominal_mass_kg / params.nominal_friction:g} kg: {kind}")
    if gradient < 0:
        lines.append(f"  critical speed sqrt(L/-K) = {limit / MPS_PER_KMH:.1f} km/h: above it the car is open-loop unstable")
        if speed > limit:
            lines.append(f"  warning: {speed_kmh:g} km/h is above the critical speed (runs, but the car alone diverges)")
    elif gradient > 0:
        lines.append(f"  characteristic speed sqrt(L/K) = {limit / MPS_PER_KMH:.1f} km/h (the yaw-rate gain peaks there)")
    gain = params.yaw_rate_gain(speed)
    lines.append(f"  steady-state yaw-rate gain r/delta_f at {speed_kmh:g} km/h = "
                 + (f"{gain:.4g} 1/s" if gain != float("inf") else "infinite (at the critical speed)"))
    return "\n".join(lines), data
