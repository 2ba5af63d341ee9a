"""SUMO as the host of the engine's loop: the ego drives its route in real traffic.

Per sample (the engine's steps, see :mod:`dobdrive.agent.engine`):

1. measure -- the ego's pose and lane from SUMO (the getters; a subscription in
   sumo-gui), front bumper -> CG, projected on the route's lane centre line:
   arc length s, lateral offset e, heading error dpsi and y = e + l_s sin(dpsi)
   (eq. 1); the crosswind of the zone polygon that contains the CG; the leader
   (in traffic: read right after the step, subscribed in sumo-gui).
4. move    -- ``moveToXY(..., keepRoute=2)`` with the plant's new front-bumper pose
   (lanes matched within :data:`dobdrive.agent.sumo_adapter.MATCH_RADIUS_M`).
5. step    -- ``simulation.step()`` (and the leader), then in traffic ``setPreviousSpeed`` with the
   true speed and the incident counters.

The ego's speed in traffic follows its leader with SUMO's own car-following
model for the ego's vType (``vehicle.getFollowSpeed``, the default) or with
the intelligent driver model of :mod:`dobdrive.agent.longitudinal` (``longitudinal =
"idm"``), never above the set speed.  Leaving the road (no lane for 0.1 s),
collisions and teleports are counted; a one-step lane dropout at a junction
(cf. SUMO issue #7459) is not leaving the road.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

from dobdrive.agent.areas import ZonePolygons
from dobdrive.agent.engine import OFF_ROAD_CONFIRM_STEPS, OffRoadWatch, Outcome, road_end_note
from dobdrive.agent.errors import SumoError
from dobdrive.agent.longitudinal import IDM, idm_acceleration
from dobdrive.agent.sumo_adapter import SumoAdapter, cg_to_sumo_pose
from dobdrive.agent.status import RunStatus

__all__ = ["SumoHost", "FRONT_OVERHANG_M", "LEAD_IN_S"]

FRONT_OVERHANG_M = 0.9  # front axle to front bumper (the ego vType is 4.9 m long)
EGO_MIN_GAP_M = 2.0  # the ego vType's minGap (SUMO's leader gap excludes it)
LEAD_IN_S = 20.0  # steady-state start: seconds driven in the world before the recording begins
LEADER_RANGE_M = 150.0


class SumoHost:
    """The SUMO host (libsumo, or sumo-gui over TraCI with ``gui=True``).

    Parameters
    ----------
    config_file : path
        The ``.sumocfg`` (network, traffic, zone polygons).
    track : PolylineTrack
        The centre line the ego is measured against (its lane through the route).
    origin_m : float
        Arc length on ``track`` where the road's s = 0 lies.
    edges : sequence of (edge id, s_begin, s_end)
        The route's edges in driving order with their arc-length span on ``track``.
    lane_index : int or sequence of int
        The ego's lane index: one for every edge, or one per edge of ``edges`` (a route whose lane index changes
        along SUMO's connections).
    params : VehicleParams
        For the CG <-> front-bumper conversion and the preview distance.
    set_speed_mps : float
        The ego's set (and highest) speed [m/s].
    dt : float
        Sample time [s]; must equal the configuration's step length.
    longitudinal : str
        ``sumo`` (SUMO's car-following for the ego vType) or ``idm``.
    zone_count : int or None
        Crosswind polygons the network must hold (a stale network otherwise).
    lane_check : bool
        Count samples outside the ego's lane (off for a road whose reference changes lanes).
    lane_ids : collection of str, optional
        The ids of the ego's lanes along the route, junctions' internal lanes included (default: every lane
        whose id ends in ``_<lane_index>``).
    route_length_m : float or None
        An open route's length from the start: the run ends there, with a note.
    gui : bool
        sumo-gui over TraCI; the view follows the ego.
    sublane_resolution_m : float or None
        SUMO's sublane model, so that others see the ego's lateral position.
    traffic : bool
        Other vehicles may drive in this world (the default).  ``False`` for a world known to hold the ego
        alone (a generated network without background traffic, where SUMO never teleports): no leader
        subscription, no incident queries and no ``setPreviousSpeed`` (sumo-gui still gets it), since there is
        no leader to follow, nobody to follow the ego and a collision needs another vehicle; should a vehicle
        other than the ego be inserted all the same, all three start then.
    """

    name = "sumo"

    def __init__(self, config_file, track, origin_m: float, edges, lane_index: int, params, set_speed_mps: float,
                 dt: float, *, closed: bool = True, longitudinal: str = "sumo", zone_count: int | None = None,
                 lane_check: bool = True, route_length_m: float | None = None, gui: bool = False,
                 sublane_resolution_m: float | None = None, laps: int = 1, traffic_radius_m: float = 0.0,
                 net_folder: str = "", screenshot=None, lane_ids=None, traffic: bool = True) -> None:
        self.adapter = SumoAdapter(config_file, sublane_resolution_m=sublane_resolution_m, gui=gui,
                                   extra_args=("--step-length", f"{dt:g}"))
        self.track = track
        self.origin_m = float(origin_m)
        self.edges = list(edges)
        self.closed = closed
        self.laps = max(1, int(laps))
        indices = [int(lane_index)] * len(self.edges) if isinstance(lane_index, int) else [int(v) for v in lane_index]
        if len(indices) != len(self.edges):
            raise SumoError(f"lane: {len(indices)} lane indices for {len(self.edges)} edges")
        self.lane_indices = indices
        self.lane_index = indices[0]
        self.lane_ids = frozenset(lane_ids) if lane_ids is not None else None
        self.preview_m = params.preview_distance_m
        self.cg_to_front = params.cg_to_front_axle_m + FRONT_OVERHANG_M
        self.set_speed = float(set_speed_mps)
        self.dt = float(dt)
        self.longitudinal = longitudinal
        self.zone_count = zone_count
        self.lane_check = lane_check
        self.end_m = float(route_length_m) if route_length_m is not None else math.inf
        self.traffic_radius_m = traffic_radius_m
        self.traffic = bool(traffic)
        self._alone = False  # no other vehicle so far in a world declared without traffic
        self.net_folder = net_folder
        # sumo-gui: (path [.png], run time t [s]) of one shot of the view, written by sumo-gui under a temporary
        # name and renamed when the run closes
        self.screenshot = (Path(screenshot[0]), float(screenshot[1])) if screenshot else None
        if self.screenshot and not gui:
            raise SumoError("screenshot: needs sumo-gui (gui=True)")
        self._shot_at = math.inf  # the run time [s] from which the pending shot is taken (inf: none pending)
        self.summary_extra: dict = {}
        self.idm = IDM()
        self.event = None
        self._lap = track.length_m if closed else None
        self.counts = {"collisions": 0, "teleports": 0, "lane_violations": 0}
        self.watch = OffRoadWatch(OFF_ROAD_CONFIRM_STEPS)

    # -- protocol -----------------------------------------------------------------------
    def placement(self):
        return self.track, self.origin_m

    def _route_from(self, s_on_track: float) -> tuple[list[str], float, float, int]:
        """The ego's route from the edge that holds ``s_on_track`` (laps repeated on a loop), the offset on
        that edge, the edge's length and the ego's lane index there.  An edge's span runs to the next edge (its
        junction included)."""
        ids = [e[0] for e in self.edges]
        s = s_on_track % self.track.length_m if self.closed else s_on_track
        index = 0
        for i, (_, begin, _end) in enumerate(self.edges):
            if begin <= s:
                index = i
        _, begin, end = self.edges[index]
        route = ids[index:] + (ids * self.laps + ids[:index] if self.closed else [])
        return route, s - begin, end - begin, self.lane_indices[index]

    def open(self, plant) -> None:
        """Start SUMO, insert the ego on its route and place it where the plant is."""
        adapter = self.adapter
        adapter.start()
        try:
            x, y, heading = plant.pose()
            s_track = self.track.project(x, y)[0]
            route, offset, edge_length, lane = self._route_from(s_track)
            depart = min(max(offset + self.cg_to_front, 1.0), max(edge_length - 1.0, 0.1))
            adapter.add_ego(route, lane, depart, self.set_speed, leader=self.traffic)
            self._alone = not self.traffic
            self._check_alone()
            zones = [{"id": p["id"], "shape": p["shape"], "force_n": float(p["params"]["force_n"] or 0.0)}
                     for p in adapter.polygons("crosswind")]
            if self.zone_count is not None and len(zones) != self.zone_count:
                raise SumoError(f"crosswind: the network has {len(zones)} zone polygons, the scenario {self.zone_count}")
            self.zones = ZonePolygons(zones) if zones else None
            self._move(x, y, heading)
            adapter.step()
            adapter.set_ego_speed(self.set_speed)
            if self.traffic_radius_m:
                adapter.subscribe_traffic(radius_m=self.traffic_radius_m)
            adapter.gui_follow_ego()
            self._accel = adapter.ego_accel_mps2()
        except BaseException:
            adapter.close()
            raise
        self._shot_at = self.screenshot[1] - 0.5 * self.dt if self.screenshot is not None else math.inf
        self.event = None
        self.watch.reset()
        self._leader = ("", -1.0)
        self._next_speed = self.set_speed
        self._lane_suffix = f"_{self.lane_index}"
        self._own_lanes: dict[str, bool] = {}  # lane id -> is one of the ego's (the route's few lanes)
        self._was_on_road = False  # the last sample's
        self._per_step_calls()

    def _per_step_calls(self) -> None:
        """Bind what every sample calls, once a run is open (so a step looks up no attributes of other objects)."""
        self._read_ego, self._project, self._watch = self.adapter.ego, self.track.project, self.watch.update
        self._move_ego = self.adapter.move_ego

    def measure(self, plant, time_s: float):
        """The sample (engine protocol): (s [m], e [m], dpsi [rad], y [m], crosswind [N], CG pose (x [m], y [m],
        heading [rad])) of the ego SUMO placed, projected on the track; the off-road, lane and route-end checks."""
        if time_s >= self._shot_at:  # (one test a sample: inf while no shot is pending)
            self._shot_at = math.inf
            self.adapter.gui_screenshot(self._shot_temporary())
        front_x, front_y, angle_deg, lane_id, leader = self._read_ego()
        heading = math.radians(90.0 - angle_deg)
        # front_bumper_to_cg's arithmetic, inline (a call less a sample)
        cg_x, cg_y = front_x - self.cg_to_front * math.cos(heading), front_y - self.cg_to_front * math.sin(heading)
        s_track, lateral, tangent = self._project(cg_x, cg_y)
        dpsi = heading - tangent
        dpsi = math.atan2(math.sin(dpsi), math.cos(dpsi))
        y = lateral + self.preview_m * math.sin(dpsi)
        s = s_track - self.origin_m
        if self._lap is not None:
            s %= self._lap
        if not lane_id or not self._was_on_road:  # (a sample on the road after one changes nothing in the watch)
            left = self._watch(lane_id != "", time_s, cg_x, cg_y)
            if left is not None and self.event is None:
                self.event = left
        self._was_on_road = lane_id != ""
        if lane_id and self.lane_check and time_s >= 0.0:
            own = self._own_lanes.get(lane_id)
            if own is None:
                own = self._own_lanes[lane_id] = self._on_own_lane(lane_id)
            if not own:
                self.counts["lane_violations"] += 1
        if s >= self.end_m and self.event is None:
            self.event = Outcome(RunStatus.OK, None, time_s, note=road_end_note(time_s, self.end_m))
        self._leader = leader
        zones = self.zones
        wind = zones.force_at(cg_x, cg_y) if zones is not None else 0.0
        return s, lateral, dpsi, y, wind, (cg_x, cg_y, heading)

    def _on_own_lane(self, lane_id: str) -> bool:
        if self.lane_ids is not None:
            return lane_id in self.lane_ids
        return lane_id.endswith(self._lane_suffix)

    def next_speed(self, speed_mps: float) -> float:
        leader_id, gap = self._leader
        set_speed = self.set_speed
        if self.longitudinal == "idm":
            if leader_id and 0.0 <= gap < LEADER_RANGE_M:
                accel = idm_acceleration(speed_mps, set_speed, gap + EGO_MIN_GAP_M, self.adapter.speed_of(leader_id),
                                         self.idm)
            else:
                accel = idm_acceleration(speed_mps, set_speed, None, 0.0, self.idm)
            speed = max(0.0, speed_mps + accel * self.dt)
        else:
            speed = min(set_speed, speed_mps + self._accel * self.dt)
            if leader_id and 0.0 <= gap < LEADER_RANGE_M:
                speed = min(speed, self.adapter.follow_speed(speed_mps, gap, self.adapter.speed_of(leader_id), leader_id))
            speed = max(0.0, speed)
        self._next_speed = speed
        return speed

    def _move(self, x: float, y: float, heading: float) -> None:
        self.adapter.move_ego(*cg_to_sumo_pose(x, y, heading, self.cg_to_front))

    def move(self, plant) -> None:
        """Place the ego where the plant is (engine protocol); SUMO moves it at the next step."""
        x, y, heading = plant.pose()
        self._move_ego(*cg_to_sumo_pose(x, y, heading, self.cg_to_front))

    def _check_alone(self) -> bool:
        """True while the ego is the only vehicle ever inserted in a world declared without traffic; at the
        first other vehicle the leader subscription starts (and the incident queries with it)."""
        if self._alone and self.adapter.departed > 1:
            self._alone = False
            self.adapter.subscribe_leader()
        return self._alone

    def step(self) -> None:
        """One SUMO step; in traffic, SUMO is told the ego's true speed and the incidents of the step counted."""
        adapter = self.adapter
        if not self._alone:
            colliding, teleporting = adapter.step_in_traffic(self._next_speed)
        else:
            adapter.step()
            if adapter.departed <= 1 or self._check_alone():  # still alone (the first test without a call)
                # nobody reads the ego's speed in SUMO (no one follows it, and its placement is moveToXY's), but
                # sumo-gui shows it
                if adapter.gui:
                    adapter.set_ego_speed(self._next_speed)
                return
            adapter.set_ego_speed(self._next_speed)
            colliding, teleporting = adapter.incident_counts()
        if colliding or teleporting:
            collided, teleported = adapter.ego_incidents()
            self.counts["collisions"] += collided
            self.counts["teleports"] += teleported

    def traffic_snapshot(self) -> list:
        return self.adapter.traffic_poses() if self.traffic_radius_m else []

    def close(self) -> None:
        self.adapter.close()
        if self.screenshot:
            self._publish_shot()

    def _shot_temporary(self) -> Path:
        path = self.screenshot[0]
        return path.with_name(f".{path.stem}.partial{path.suffix}")

    def _publish_shot(self) -> None:
        """Rename the shot sumo-gui wrote (it draws it shortly after the request)."""
        temporary = self._shot_temporary()
        deadline = time.monotonic() + 5.0
        while not temporary.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        if temporary.exists():
            os.replace(temporary, self.screenshot[0])
            self.summary_extra["screenshot"] = str(self.screenshot[0])
        else:
            self.summary_extra["screenshot"] = ""

    def time_libsumo(self, cg_poses, speeds, full: bool = False) -> float:
        """Benchmark (``dobdrive bench``): open the world, replay the libsumo calls of a hosted run along its
        CG poses (x [m], y [m], heading [rad]) and speeds [m/s], close; the CPU time [s] of the calls
        (:meth:`dobdrive.agent.sumo_adapter.SumoAdapter.time_stepping`)."""
        self.open(_Placed(cg_poses[0]))
        try:
            front = [cg_to_sumo_pose(x, y, heading, self.cg_to_front) for x, y, heading in cg_poses]
            return self.adapter.time_stepping(front, speeds, full)
        finally:
            self.close()

    def summary(self) -> dict:
        return {**self.counts, "lane_dropouts": self.watch.dropouts, "longitudinal": self.longitudinal, "net_folder": self.net_folder,
                "vehicles_seen": max(0, getattr(self.adapter, "departed", 1) - 1),  # other vehicles inserted
                **self.summary_extra}


class _Placed:
    """A stand-in plant for :meth:`SumoHost.time_libsumo`: only its pose."""

    def __init__(self, pose) -> None:
        self._pose = tuple(pose)

    def pose(self):
        return self._pose
