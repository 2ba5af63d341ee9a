"""The contracts where the engine meets its parts: controller, plant, host and sink, as typing protocols.

Each is structural (:class:`typing.Protocol`): a class is a controller, a plant,
a host or a sink by having these members, not by inheriting from anything; the
built-ins are written to them, and :class:`dobdrive.agent.engine.Case` is typed
with them.  They are ``runtime_checkable``, so ``isinstance(obj, Controller)``
tells whether the *required* members exist (not their signatures).

The optional hooks of a controller (``warm_start``, ``schedule_speed``,
``estimate``, ``delay_estimate_s``, ``step_deviation``) are documented once, in
:mod:`dobdrive.agent.controllers.contract` (its ``HOOKS``), and looked up there
by the engine; the optional members of a sink (``flush``, ``unsent_from``) are
documented on :class:`Sink`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

if TYPE_CHECKING:
    from dobdrive.agent.controllers.contract import Measurement

__all__ = ["Controller", "Plant", "Host", "Sink"]


@runtime_checkable
class Controller(Protocol):
    """A lateral controller: built as ``cls(context, **options)``, then ``reset()`` and ``step(m)`` per sample."""

    def reset(self) -> None:
        """Return to the state before the first sample (a rest start)."""

    def step(self, m: "Measurement") -> float:
        """The steering command for one measurement [rad], before the actuator's CAN delay."""


@runtime_checkable
class Plant(Protocol):
    """The car's lateral dynamics, advanced one sample at a time (:mod:`dobdrive.agent.plants`)."""

    def start_at(self, path_state, arc_length_m: float, track=None, origin_m: float = 0.0,
                 steering_rad: float = 0.0) -> None:
        """Put the car at ``path_state`` = (beta [rad], r [rad/s], dpsi [rad], y [m]) at ``arc_length_m`` [m]."""

    def step(self, steering_rad: float, wind_force_n: float, speed_mps: float, next_speed_mps: float) -> None:
        """Advance one sample with the front-wheel command [rad], the crosswind [N] and the speed [m/s]."""

    def pose(self) -> tuple[float, float, float]:
        """The CG's world pose: x [m], y [m], heading [rad]."""

    @property
    def yaw_rate_rps(self) -> float:
        """The yaw rate r [rad/s]."""


@runtime_checkable
class Host(Protocol):
    """The world the ego drives in: none (:class:`dobdrive.agent.engine.NoHost`) or SUMO
    (:class:`dobdrive.agent.sumo_host.SumoHost`)."""

    name: str  #: "none", "sumo"
    event: object  #: None, or the :class:`~dobdrive.agent.engine.Outcome` the run must end with now (left the road)

    def placement(self) -> tuple:
        """(track, origin [m]): where path-frame states live in the world."""

    def open(self, plant: Plant) -> None:
        """Start the world and insert the ego where the plant is."""

    def measure(self, plant: Plant, time_s: float) -> tuple:
        """(s [m], e [m], dpsi [rad], y [m], crosswind [N], pose (x, y, heading) or None) of this sample."""

    def next_speed(self, speed_mps: float) -> float:
        """The ego's speed for the next sample [m/s] (constant without traffic, the ACC's in it)."""

    def move(self, plant: Plant) -> None:
        """Place the ego where the plant is."""

    def step(self) -> None:
        """Advance the world one sample."""

    def close(self) -> None:
        """End the world (idempotent)."""

    def summary(self) -> dict:
        """What the host adds to a run's summary."""

    def traffic_snapshot(self) -> list:
        """The other vehicles now (recorded every ``traffic_every`` samples)."""


@runtime_checkable
class Sink(Protocol):
    """A live recorder fed by the loop: ``start(case)``, then ``samples(trace, start, stop)`` every ``block``
    samples (it reads them with ``trace.window``), then ``finish()``.

    Optional members: ``flush(trace)`` (called instead of the last ``samples`` at the end of the run) and
    ``unsent_from() -> int`` (the first sample it has not sent yet: the trace keeps samples until it has).
    """

    block: int  #: samples per call of ``samples`` (0: only at the end)

    def start(self, case) -> None:
        """Before the first sample: the run's case."""

    def samples(self, trace, start: int, stop: int) -> None:
        """The recorded samples ``start`` .. ``stop`` - 1 are in ``trace`` (a :class:`~dobdrive.agent.engine.Trace`)."""

    def finish(self) -> None:
        """After the last sample."""
