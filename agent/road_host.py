"""The host without a world (:class:`NoHost`: the road itself is the host), and what every host judges alike:
leaving the road (:class:`OffRoadWatch`) and the end of an open road (:func:`road_end_m`, :func:`road_end_note`)."""

from __future__ import annotations

import math

from dobdrive.agent.outcome import Outcome
from dobdrive.agent.plants import PathFramePlant
from dobdrive.agent.road import ZonesAlongRoad, zones_along
from dobdrive.agent.status import RunStatus

__all__ = ["NoHost", "OffRoadWatch", "road_end_m", "road_end_note", "OFF_ROAD_CONFIRM_STEPS",
           "OPEN_ROAD_END_MARGIN_M"]

OFF_ROAD_CONFIRM_STEPS = 10  # samples without a lane under the car (0.1 s) that count as leaving the road


class OffRoadWatch:
    """Leaving the road, as both hosts judge it: no lane under the car for ``confirm_steps`` samples in a row.

    A shorter lane-less stretch is a dropout (counted): SUMO maps a vehicle placed by moveToXY onto no lane
    for a single step when it passes from a continuation junction's (near zero-length) internal lane to the
    next edge (cf. SUMO issue #7459).
    """

    def __init__(self, confirm_steps: int = OFF_ROAD_CONFIRM_STEPS) -> None:
        self.confirm_steps = int(confirm_steps)
        self.reset()

    def reset(self) -> None:
        self.dropouts = 0
        self._steps = 0
        self._since = None

    def update(self, on_road: bool, time_s: float, x_m: float, y_m: float) -> "Outcome | None":
        """One sample; the outcome "left the road" when the car has been off the road long enough."""
        if on_road:
            if self._steps:
                self.dropouts += 1
            self._steps = 0
            return None
        if self._steps == 0:
            self._since = (time_s, x_m, y_m)
        self._steps += 1
        if self._steps < self.confirm_steps:
            return None
        t0, x0, y0 = self._since
        where = " in the lead-in" if t0 < 0 else ""
        return Outcome(RunStatus.LEFT_ROAD, f"left the road{where} at t = {t0:.2f} s, (x, y) = ({x0:.1f}, {y0:.1f}) m", t0)


OPEN_ROAD_END_MARGIN_M = 10.0  # a run on an open road ends this far before the road ends (every host) [m]


def road_end_m(road) -> float | None:
    """Where a run on an open road ends, on every host [m] (None on a loop): ``OPEN_ROAD_END_MARGIN_M`` before
    its end, so that SUMO still has route ahead of the ego's front bumper."""
    return None if road.closed else float(road.length_m) - OPEN_ROAD_END_MARGIN_M


def road_end_note(time_s: float, end_m: float) -> str:
    """The note of a run that reached the end of an open road (the same on every host)."""
    return f"the road ended at t = {time_s:.2f} s (s = {end_m:.1f} m)"


class NoHost:
    """The run without a world: the road itself is the host.

    The measurement comes from the linear plant's path-frame state (exact), or
    from projecting a global plant's pose on the road; the crosswind acts by arc
    length; the speed is constant.

    Parameters
    ----------
    road : Road
    zones : sequence of CrosswindZone
    preview_distance_m : float
        l_s [m] (y = e + l_s sin(dpsi)).
    end_m : float, optional
        An open road's run ends where s reaches this [m] (default: the road's length).
    surface : object, optional
        The network's drivable area, ``surface.contains(x, y) -> bool`` for the front bumper (a SUMO route's
        lanes, :class:`dobdrive.agent.geometry.LaneSurface`): the car leaves the road as in SUMO.
    cg_to_front_m : float
        CG to front bumper [m] (with ``surface``).
    """

    name = "none"

    def __init__(self, road, zones=(), preview_distance_m: float = 0.0, *, end_m: float | None = None,
                 surface=None, cg_to_front_m: float = 0.0) -> None:
        self.road = road
        self._zones = zones_along(zones, road)
        self._preview_m = float(preview_distance_m)
        self._track = None
        self._end = end_m
        self.surface = surface
        self.cg_to_front_m = float(cg_to_front_m)
        self.watch = OffRoadWatch()
        self.event = None

    @property
    def zones(self) -> ZonesAlongRoad:
        """The crosswind zones along the road."""
        return self._zones

    def placement(self):
        return self.road.track(), 0.0

    @property
    def end_of_road_m(self) -> float:
        """Where a run ends along this road [m]: inf on a loop, else ``end_m`` or the road's length."""
        return math.inf if self.road.closed else float(self.road.length_m if self._end is None else self._end)

    def open(self, plant) -> None:
        self._track = self.road.track()
        self._path_frame = isinstance(plant, PathFramePlant)
        self._end_m = self.end_of_road_m
        self.watch.reset()
        self.event = None

    def measure(self, plant, time_s: float):
        if self._path_frame:
            s, e, dpsi, y = plant.path_state()
            pose = None
        else:
            x, yy, heading = plant.pose()
            s, e, tangent = self._track.project(x, yy)
            dpsi = math.atan2(math.sin(heading - tangent), math.cos(heading - tangent))
            y = e + self._preview_m * math.sin(dpsi)
            pose = (x, yy, heading)
        if self.surface is not None:
            self._watch_surface(plant, pose, time_s)
        if s >= self._end_m and self.event is None:
            self.event = Outcome(RunStatus.OK, None, time_s, note=road_end_note(time_s, self._end_m))
        return s, e, dpsi, y, self._zones.force_at(s), pose

    def _watch_surface(self, plant, pose, time_s: float) -> None:
        x, y, heading = pose if pose is not None else plant.pose()
        front_x = x + self.cg_to_front_m * math.cos(heading)
        front_y = y + self.cg_to_front_m * math.sin(heading)
        left = self.watch.update(self.surface.contains(front_x, front_y), time_s, x, y)
        if left is not None and self.event is None:
            self.event = left

    def next_speed(self, speed_mps: float) -> float:
        return speed_mps

    def move(self, plant) -> None:
        pass

    def step(self) -> None:
        pass

    def close(self) -> None:
        pass

    def summary(self) -> dict:
        if self.surface is None:
            return {}
        return {"lane_dropouts": self.watch.dropouts}

    def traffic_snapshot(self) -> list:
        return []
