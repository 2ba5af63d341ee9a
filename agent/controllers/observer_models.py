"""The observers' nominal models and filters (:mod:`dobdrive.agent.controllers.paper`'s DOB and CDOB): G_n(z) as
published, from the parameter set or scheduled with the speed; the with-actuator DOB's nominal plant behind a
steering lag and dead time, its binomial Q and the two filters of the DOB for a delayed plant; Q / G_n and Q G_n.

Pure functions of their arguments, cached (a sweep builds thousands of observers on the same models).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from dobdrive.agent.actuator import AUTOWARE_SAMPLE, ActuatorParams
from dobdrive.agent.discretize import (
    DiscreteTF,
    derived_gn_s,
    discretize_tf,
    minimum_phase_split,
    published_gn_z,
    zoh_tf,
    zoh_with_actuator,
)
from dobdrive.agent.errors import InputError
from dobdrive.agent.params import MPS_PER_KMH
from dobdrive.agent.validation import number

__all__ = ["WITH_ACTUATOR_Q_TIME_CONSTANT_S", "nominal_model_z", "with_actuator_nominal", "binomial_q_z",
           "delayed_dob_filters", "cached_ratio", "cached_product", "with_actuator_setup"]

# Q of the with-actuator DOB: 1 / (0.5 s + 1)^r, the paper's Q_DOB time constant (eq. 22 = 1 / (0.5 s + 1)^2)
# with r the nominal plant's relative degree (3 behind a lag).  Stable over the eq21 box x the actuator box
# tau 0.2-0.35 s, T_d 0.2-0.3 s with the designed PD underneath; a faster Q (0.3 s) is not (README).
WITH_ACTUATOR_Q_TIME_CONSTANT_S = 0.5


def nominal_model_z(context, nominal_model: str, discretization: str, speed_mps: float | None = None) -> DiscreteTF:
    """The observers' G_n(z): ``published``, ``params`` or ``scheduled`` (at ``speed_mps``), discretised.

    (``with-actuator``'s model needs the nominal actuator: :func:`with_actuator_nominal`.)
    """
    dt = context.sample_time_s
    if nominal_model == "with-actuator":
        raise InputError("nominal_model: with-actuator needs the nominal actuator (with_actuator_nominal)")
    if nominal_model == "published":
        return published_gn_z(dt, discretization)
    vehicle = context.vehicle
    speed = speed_mps if nominal_model == "scheduled" else vehicle.nominal_speed_kmh * MPS_PER_KMH
    num_s, den_s = derived_gn_s(vehicle, speed, vehicle.nominal_mass_kg)
    return discretize_tf(num_s, den_s, dt, discretization)


def with_actuator_nominal(context, actuator: ActuatorParams) -> tuple[DiscreteTF, int, int]:
    """(G_nA(z) without its dead time, the continuous relative degree r, the dead time N [samples]).

    ``G_nA(z) = ZOH{G_n(s) / (tau s + 1)}`` with G_n(s) of eq. (5) derived from
    ``context.vehicle`` at its nominal speed and mass (as ``params``), the lag
    discretised together with the car (as the plant does); the nominal plant
    the DOB assumes is ``G_nA(z) z^-N``.
    """
    steps = actuator.dead_time_steps(context.sample_time_s)
    return _lagged_nominal(context.vehicle, context.sample_time_s, actuator.time_constant_s) + (steps,)


@lru_cache(maxsize=64)
def _lagged_nominal(vehicle, dt: float, time_constant_s: float) -> tuple:
    """(ZOH{G_n(s) / (tau s + 1)}, its continuous relative degree), once per (parameter set, Ts, tau)."""
    num_s, den_s = derived_gn_s(vehicle, vehicle.nominal_speed_kmh * MPS_PER_KMH, vehicle.nominal_mass_kg)
    relative_degree = (len(np.trim_zeros(np.asarray(den_s, dtype=float), "f"))
                       - len(np.trim_zeros(np.asarray(num_s, dtype=float), "f"))
                       + (1 if time_constant_s > 0.0 else 0))
    return zoh_with_actuator(num_s, den_s, dt, time_constant_s, 0), relative_degree


@lru_cache(maxsize=64)
def binomial_q_z(time_constant_s: float, order: int, dt: float) -> DiscreteTF:
    """Q(z): ZOH of 1 / (tau_q s + 1)^order (unit DC gain; order 2, tau_q = 0.5 s is eq. 22)."""
    den_s = np.array([1.0])
    for _ in range(order):
        den_s = np.polymul(den_s, [time_constant_s, 1.0])
    return zoh_tf((1.0,), den_s, dt)


@lru_cache(maxsize=64)
def delayed_dob_filters(q_filter: DiscreteTF, nominal: DiscreteTF, dead_time_steps: int) -> tuple[DiscreteTF, DiscreteTF]:
    """(Q / G_m on y, Q G_u z^-N on u): the two filters of the DOB for the delayed plant ``nominal z^-N``.

    ``nominal = G_m G_u`` (:func:`dobdrive.agent.discretize.minimum_phase_split`): G_u the
    zeros on or outside the unit circle (unit DC gain), G_m the stably invertible
    rest; ``d^ = (Q / G_m) y - Q G_u z^-N u``.
    """
    g_m, g_u = minimum_phase_split(nominal)
    delay = DiscreteTF.from_coefficients((1.0,), (1.0,) + (0.0,) * dead_time_steps, nominal.dt)
    return cached_ratio(q_filter, g_m), q_filter * g_u * delay


@lru_cache(maxsize=256)
def cached_ratio(q_filter: DiscreteTF, nominal: DiscreteTF) -> DiscreteTF:
    """Q / G_n (two discrete transfer functions), computed once per pair (a sweep builds thousands of observers on
    the same models)."""
    return q_filter / nominal


@lru_cache(maxsize=256)
def cached_product(q_filter: DiscreteTF, nominal: DiscreteTF) -> DiscreteTF:
    """Q G_n (two discrete transfer functions), computed once per pair."""
    return q_filter * nominal


def with_actuator_setup(context, discretization, q_filter, nominal_time_constant_s=None, nominal_dead_time_s=None,
                         q_time_constant_s=None):
    """(nominal actuator, its dead time in samples, Q) of a with-actuator DOB, every option checked.

    Parameters
    ----------
    context : ControllerContext
        The controller's context (its vehicle and sample time).
    discretization : str
        Must be ``zoh``.
    q_filter : DiscreteTF or None
        A given Q(z), or None for the binomial Q of the nominal plant's relative degree (:func:`binomial_q_z`).
    nominal_time_constant_s, nominal_dead_time_s, q_time_constant_s : float or None
        The nominal lag [s], dead time [s] and Q's time constant [s]; None for the defaults (autoware-sample's
        lag and dead time, :data:`WITH_ACTUATOR_Q_TIME_CONSTANT_S`).

    Returns
    -------
    tuple
        (:class:`dobdrive.agent.actuator.ActuatorParams`, dead time [samples], Q(z)).
    """
    if discretization != "zoh":
        raise InputError(f"discretization: nominal_model = with-actuator needs zoh (the lag is discretised with "
                         f"the car, as the plant does; got {discretization!r})")
    values = {}
    for key, value, default in (("nominal_time_constant_s", nominal_time_constant_s, AUTOWARE_SAMPLE.time_constant_s),
                                ("nominal_dead_time_s", nominal_dead_time_s, AUTOWARE_SAMPLE.dead_time_s),
                                ("q_time_constant_s", q_time_constant_s, WITH_ACTUATOR_Q_TIME_CONSTANT_S)):
        values[key] = number(key, default if value is None else value, nan_ok=False)
    if not 0.0 < values["q_time_constant_s"] <= 10.0:
        raise InputError(f"q_time_constant_s: must be in (0, 10] s (got {values['q_time_constant_s']:g})")
    try:
        actuator = ActuatorParams("nominal", dead_time_s=values["nominal_dead_time_s"],
                                  time_constant_s=values["nominal_time_constant_s"])
        _, relative_degree, steps = with_actuator_nominal(context, actuator)
    except InputError as exc:
        raise InputError(f"nominal_{str(exc).removeprefix('actuator.')}") from None
    if q_filter is None:
        q_filter = binomial_q_z(values["q_time_constant_s"], relative_degree, context.sample_time_s)
    return actuator, steps, q_filter
