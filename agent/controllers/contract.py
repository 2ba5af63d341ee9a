"""The controller contract: what the engine gives a controller and what it takes back.

A controller is any class with this shape (the built-ins are written to it too)::

    class MyController:
        def __init__(self, context, **options):
            # context.sample_time_s, context.vehicle (the parameter set),
            # context.nominal_speed_mps, context.road.curvature_at(arc_length_m)
            ...
        def reset(self) -> None: ...
        def step(self, m) -> float:
            # m.time_s, m.lateral_deviation_m (y at the preview distance, eq. 1),
            # m.lateral_offset_m (at the CG), m.heading_error_rad, m.arc_length_m, m.speed_mps,
            # m.valid (False: the sensor's last update was lost, the values are the last received)
            # returns the steering command [rad], before the CAN delay
            ...

Optional hooks, used by the engine when present (looked up with ``getattr``):

``warm_start(steering_rad, curvature_1pm)``
    Called *instead of* ``reset()`` before the warm-up of a steady-state start:
    the car is in steady cornering on an arc of ``curvature_1pm`` [1/m] with the
    steady front-wheel angle ``steering_rad`` [rad] in the CAN delay line.  The
    engine then runs the whole loop on that arc (60 s) so that the
    controller's states settle before t = 0; ``context.road`` answers the arc's
    curvature for arc lengths before the run's start.
``schedule_speed(speed_mps)``
    Called before ``step`` whenever the measured speed differs from the last
    call's (the SUMO host, where the ACC changes the speed): adapt gains or
    models.  The speed is also in every measurement (``m.speed_mps``).
``estimate``
    A float attribute, read after every step and recorded as the observer's
    estimate (a DOB's d^ [rad], a CDOB's correction [m]).
``delay_estimate_s``
    A float attribute: the controller's estimate of the round-trip delay [s], recorded.
``step_deviation(lateral_deviation_m, lateral_reference_m) -> float``
    For a controller whose ``step(m)`` reads only ``m.lateral_deviation_m`` and
    ``m.lateral_reference_m``: the same command from those two floats, so the
    engine builds no :class:`Measurement` per sample (the paper's PD, DOB and
    CDOB have it).  Used only when the class that defines ``step`` defines it
    too (:func:`deviation_step`): a subclass that overrides ``step`` alone keeps
    its own ``step``.

Sign conventions: lateral deviations and offsets are positive to the left of
the road's direction of travel, headings are mathematical (counter-clockwise
positive), a positive steering angle turns left.  ``m.lateral_reference_m`` is
a lateral reference the controller should hold (0: the road's centre line; the
model-regulation checks of eq. 13 set it).
"""

from __future__ import annotations

from dataclasses import dataclass

from dobdrive.agent.params import VehicleParams
from dobdrive.agent.validation import Field

__all__ = ["Measurement", "ControllerContext", "HOOKS", "Hooks", "hooks_of", "option_in_range", "deviation_step"]

HOOKS = ("warm_start", "schedule_speed", "estimate", "delay_estimate_s", "step_deviation")  # documented above


class Measurement:
    """What the controller sees at one sample (after the sensor's CAN delay, if any).

    Attributes
    ----------
    time_s : float
        Time the measurement was taken [s] (t = 0 is the start of the recorded run).
    lateral_deviation_m : float
        y, the lateral deviation at the preview distance l_s (eq. 1) [m].
    lateral_offset_m : float
        e, the lateral offset of the centre of gravity from the road [m]; y = e + l_s sin(dpsi).
    heading_error_rad : float
        dpsi, vehicle heading minus the road's tangent heading [rad].
    arc_length_m : float
        s, the distance along the road of the CG's projection [m].
    speed_mps : float
        V, the vehicle speed [m/s].
    lateral_reference_m : float
        r, the lateral reference [m] (0: follow the road).
    valid : bool
        False when the sensor's last update was lost (a dropout): the values are the last ones received.
    """

    __slots__ = ("time_s", "lateral_deviation_m", "lateral_offset_m", "heading_error_rad", "arc_length_m",
                 "speed_mps", "lateral_reference_m", "valid")

    def __init__(self, time_s: float, lateral_deviation_m: float, lateral_offset_m: float, heading_error_rad: float,
                 arc_length_m: float, speed_mps: float, lateral_reference_m: float = 0.0, valid: bool = True) -> None:
        self.time_s = time_s
        self.lateral_deviation_m = lateral_deviation_m
        self.lateral_offset_m = lateral_offset_m
        self.heading_error_rad = heading_error_rad
        self.arc_length_m = arc_length_m
        self.speed_mps = speed_mps
        self.lateral_reference_m = lateral_reference_m
        self.valid = valid

    def __repr__(self) -> str:
        fields = ", ".join(f"{name}={getattr(self, name)!r}" for name in self.__slots__)
        return f"Measurement({fields})"


@dataclass(frozen=True)
class ControllerContext:
    """What a controller knows about its case, given once at construction.

    Attributes
    ----------
    sample_time_s : float
        Ts [s].
    vehicle : VehicleParams
        The parameter set (the controller's nominal car; the true mass and
        friction of the case are not in it).
    nominal_speed_mps : float
        The speed the run is set to drive [m/s] (in traffic the actual speed is
        ``m.speed_mps``).
    road : Road
        The road ahead: ``road.curvature_at(arc_length_m)`` [1/m] (a float in, a
        float out), ``road.point_at``, ``road.heading_at``, ``road.length_m``,
        ``road.closed`` (see :mod:`dobdrive.agent.road`).
    """

    sample_time_s: float
    vehicle: VehicleParams
    nominal_speed_mps: float
    road: object


def option_in_range(name: str, value, low: float, high: float, low_open: bool = False) -> float:
    """A controller option checked at construction: ``value`` as a float if it is a finite number in [low, high]
    (or (low, high] with ``low_open``).

    The option is a :class:`~dobdrive.agent.validation.Field` declared here, as its bounds may depend on the
    case (the sample time, another option), and checked by the code every field is checked by.

    Raises
    ------
    InputError
        ``name: must be in [low, high] (got value)``, one line for the user.
    """
    return Field(name, "float", low, high, low_open=low_open).check(value)


def deviation_step(controller):
    """The controller's bound ``step_deviation`` hook, or None.

    None too when the class whose ``step`` the controller uses does not define
    ``step_deviation`` itself (a subclass that overrides ``step`` alone): the
    hook is a faster ``step``, never a different one.
    """
    hook = getattr(controller, "step_deviation", None)
    if hook is None:
        return None
    for klass in type(controller).__mro__:
        if "step" in klass.__dict__:
            return hook if "step_deviation" in klass.__dict__ else None
    return None


@dataclass(frozen=True)
class Hooks:
    """The optional hooks (:data:`HOOKS`, documented in this module's docstring) one controller has.

    Attributes
    ----------
    warm_start, schedule_speed : callable or None
        The bound methods, or None where the controller has none.
    estimate, delay_estimate_s : bool
        Whether the controller has these attributes (the engine reads them after every step).
    step_deviation : callable or None
        :func:`deviation_step` of the controller.
    """

    warm_start: object = None
    schedule_speed: object = None
    estimate: bool = False
    delay_estimate_s: bool = False
    step_deviation: object = None


def hooks_of(controller) -> Hooks:
    """The hooks of :data:`HOOKS` that ``controller`` has: the one place the engine looks them up."""
    return Hooks(warm_start=getattr(controller, "warm_start", None),
                 schedule_speed=getattr(controller, "schedule_speed", None),
                 estimate=hasattr(controller, "estimate"), delay_estimate_s=hasattr(controller, "delay_estimate_s"),
                 step_deviation=deviation_step(controller))
