"""The one module that talks to SUMO: libsumo in-process, or TraCI to sumo-gui (the same interface).

Conventions converted here (pure functions, round-trip tested):

- position: the model uses the centre of gravity (CG); SUMO uses the front-bumper
  centre (``moveToXY`` takes it, ``getPosition`` returns it);
- heading: the model uses the mathematical heading [rad] (0 = +x, counter-
  clockwise); SUMO uses navigational degrees (0 = north, clockwise).

libsumo allows one simulation per process: :class:`SumoAdapter` refuses a second
concurrent start instead of silently replacing the first.  With ``gui=True`` the
simulation runs in sumo-gui, driven over TraCI (the ``traci`` package); every
call below is the same for both.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import subprocess
import sys
import time
import warnings

from dobdrive.agent.errors import SumoError

__all__ = [
    "heading_to_sumo_deg",
    "sumo_deg_to_heading",
    "cg_to_front_bumper",
    "front_bumper_to_cg",
    "cg_to_sumo_pose",
    "SumoAdapter",
    "sumo_binary",
]

_ACTIVE = {"adapter": None}


GUI_WINDOW_SIZE = "1600,1000"  # sumo-gui's window [px]: the view a --screenshot saves


def heading_to_sumo_deg(heading_rad: float) -> float:
    """Mathematical heading [rad] -> SUMO angle [deg] in [0, 360)."""
    return (90.0 - math.degrees(heading_rad)) % 360.0


def sumo_deg_to_heading(angle_deg: float) -> float:
    """SUMO angle [deg] -> mathematical heading [rad] in (-pi, pi]."""
    heading = math.radians(90.0 - angle_deg)
    return math.atan2(math.sin(heading), math.cos(heading))


def cg_to_front_bumper(x_m: float, y_m: float, heading_rad: float, cg_to_front_m: float) -> tuple[float, float]:
    """CG position -> front-bumper centre [m]."""
    return x_m + cg_to_front_m * math.cos(heading_rad), y_m + cg_to_front_m * math.sin(heading_rad)


def cg_to_sumo_pose(x_m: float, y_m: float, heading_rad: float, cg_to_front_m: float) -> tuple[float, float, float]:
    """CG pose -> what ``moveToXY`` takes: (front-bumper x [m], y [m], SUMO angle [deg]); the arithmetic of
    :func:`cg_to_front_bumper` and :func:`heading_to_sumo_deg`, in one call (the SUMO host's per-step move)."""
    return (x_m + cg_to_front_m * math.cos(heading_rad), y_m + cg_to_front_m * math.sin(heading_rad),
            (90.0 - math.degrees(heading_rad)) % 360.0)


def front_bumper_to_cg(x_m: float, y_m: float, heading_rad: float, cg_to_front_m: float) -> tuple[float, float]:
    """Front-bumper centre -> CG position [m]."""
    return x_m - cg_to_front_m * math.cos(heading_rad), y_m - cg_to_front_m * math.sin(heading_rad)


def _libsumo():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import libsumo
    return libsumo


def sumo_binary(gui: bool = False) -> str:
    """The ``sumo`` (or ``sumo-gui``) binary of the eclipse-sumo wheel."""
    name = "sumo-gui" if gui else "sumo"
    try:
        import sumolib

        binary = sumolib.checkBinary(name)
    except Exception:  # noqa: BLE001 - sumolib missing or confused: fall back to PATH
        binary = shutil.which(name) or name
    if not (os.path.isfile(binary) or shutil.which(binary)):
        raise SumoError(f"{name}: not found (install the eclipse-sumo wheel: pip install eclipse-sumo)")
    return binary


INSERT_WAIT_STEPS = 500  # steps the ego's insertion may wait for its spot to clear
# moveToXY's search radius [m] for the lane it maps the ego onto (SUMO's default: 100 m).  SUMO scores every lane
# of every edge within it (a pass over each lane's shape points), so the radius sets what a call costs; a lane
# farther than this cannot be the match while the ego is within 2.65 m of its own lane (the lane width plus the
# vehicle width, halved: beyond that SUMO puts the ego off the road whichever lane it matched).
MATCH_RADIUS_M = 20.0
LEADER_RANGE_M = 200.0  # the leader subscription's look-ahead [m]
# SUMO formats its "performs emergency braking" warning whenever a vehicle brakes harder than its vType's decel, even
# with --no-warnings (which every sumocfg dobdrive writes sets: the text is dropped once formatted).  The ego, placed
# by moveToXY and told its true speed by setPreviousSpeed, "brakes" so most steps in traffic: a few microseconds of
# string formatting a step.  The threshold (of the braking's share of the emergency reserve) gates that warning and
# nothing else (MSVehicle::updateState); no braking reaches this one.
EMERGENCY_WARNING_THRESHOLD = "1e12"
NO_LEADER = ("", -1.0)  # (leader id, gap [m]) when there is none


class SumoAdapter:
    """Start/close a SUMO simulation and move the ego in it.

    Parameters
    ----------
    config_file : path
        The ``.sumocfg``.
    sublane_resolution_m : float, optional
        Turns on the sublane model (``--lateral-resolution``), so other vehicles
        see the ego's lateral offset.
    extra_args : sequence of str, optional
        More SUMO options.
    gui : bool
        Run in sumo-gui over TraCI instead of libsumo.
    """

    EGO = "ego"

    def __init__(self, config_file, sublane_resolution_m: float | None = None, extra_args=(), gui: bool = False) -> None:
        self.config_file = os.fspath(config_file)
        self.sublane_resolution_m = sublane_resolution_m
        self.extra_args = tuple(extra_args)
        self.gui = bool(gui)
        self._sumo = None
        self.departed = 0
        self._moved = False  # a moveToXY waits for the next step
        self._k = None  # the module with the TraCI constants
        self._ego_vars = ()
        self.leader_subscribed = False
        self._decel: dict[str, float] = {}

    # -- life cycle -----------------------------------------------------------
    def start(self) -> "SumoAdapter":
        """Start the simulation (one per process)."""
        if _ACTIVE["adapter"] is not None:
            raise SumoError("sumo: a simulation is already running in this process (libsumo allows one); close it first")
        args = self.command_args()
        if self.gui:
            import traci
            import traci.constants

            sumo = traci
            self._k = traci.constants  # traci keeps its constants apart; libsumo has them on the module
            try:
                # sumo-gui's output and traci's connection notes would mix into ours (``--json`` on stdout)
                with contextlib.redirect_stdout(sys.stderr):
                    traci.start([sumo_binary(gui=True), *args, "--start", "--quit-on-end",
                                 "--window-size", GUI_WINDOW_SIZE], label="dobdrive",
                                stdout=subprocess.DEVNULL)
            except Exception as exc:  # noqa: BLE001 - traci raises FatalTraCIError / OSError
                raise SumoError(f"sumo-gui: cannot start with {self.config_file}: {_last_line(exc)}") from None
        else:
            sumo = _libsumo()
            self._k = sumo
            try:
                sumo.simulation.start(["sumo", *args])
            except Exception as exc:  # noqa: BLE001 - libsumo raises its own TraCIException / FatalError
                raise SumoError(f"sumo: cannot start with {self.config_file}: {_last_line(exc)}") from None
        self._sumo = sumo
        self._bind(sumo)
        self._moved = False
        self.departed = 0  # vehicles inserted so far (the ego included)
        _ACTIVE["adapter"] = self
        return self

    def _bind(self, sumo) -> None:
        """The calls made every step, bound once (a step's Python then looks up no module attributes)."""
        vehicle, simulation = sumo.vehicle, sumo.simulation
        self._position, self._angle, self._lane_id = vehicle.getPosition, vehicle.getAngle, vehicle.getLaneID
        self._results, self._move_to_xy = vehicle.getSubscriptionResults, vehicle.moveToXY
        self._previous_speed = vehicle.setPreviousSpeed
        self._step, self._departed_number = simulation.step, simulation.getDepartedNumber
        self._colliding, self._teleporting = simulation.getCollidingVehiclesNumber, simulation.getStartingTeleportNumber
        self._get_leader = vehicle.getLeader
        self._leader = NO_LEADER  # (leader id, gap [m]) after the last step (libsumo)

    def command_args(self) -> list[str]:
        """SUMO's command-line options for this simulation (after the binary's name)."""
        args = ["-c", self.config_file, "--seed", "1", "--emergencydecel.warning-threshold", EMERGENCY_WARNING_THRESHOLD]
        if self.sublane_resolution_m:
            args += ["--lateral-resolution", f"{self.sublane_resolution_m:g}"]
        return args + list(self.extra_args)

    def close(self) -> None:
        """Close the simulation (safe to call twice).

        libsumo keeps a vehicle's pending ``moveToXY`` in a table that outlives the simulation: closed with one
        pending (a run stopped between the move and the step, by Ctrl-C), the next simulation in this process
        cannot insert its ego.  So a pending move is stepped through first.
        """
        if self._sumo is not None:
            try:
                if self._moved and not self.gui:
                    self._sumo.simulation.step()
            except Exception:  # noqa: BLE001 - closing anyway
                pass
            try:
                self._sumo.close() if self.gui else self._sumo.simulation.close()
            except Exception:  # noqa: BLE001 - closing a dead connection
                pass
            finally:
                self._sumo = None
                if _ACTIVE["adapter"] is self:
                    _ACTIVE["adapter"] = None

    def __enter__(self) -> "SumoAdapter":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def running(self) -> bool:
        """True between start and close."""
        return self._sumo is not None

    # -- network queries ------------------------------------------------------
    def lane_shape(self, lane_id: str) -> list[tuple[float, float]]:
        """Shape of a lane [m]."""
        try:
            return list(self._sumo.lane.getShape(lane_id))
        except Exception:  # noqa: BLE001
            raise SumoError(f"lane: no lane {lane_id!r} in the network") from None

    def polygons(self, polygon_type: str) -> list[dict]:
        """Polygons of a type: id, shape, and their parameters."""
        sumo = self._sumo
        out = []
        for pid in sumo.polygon.getIDList():
            if sumo.polygon.getType(pid) != polygon_type:
                continue
            params = {key: sumo.polygon.getParameter(pid, key) for key in ("force_n", "start_m", "end_m")}
            out.append({"id": pid, "shape": list(sumo.polygon.getShape(pid)), "params": params})
        return out

    # -- the ego ----------------------------------------------------------------
    def add_ego(self, edges, lane_index: int, front_position_m: float, speed_mps: float, type_id: str = "ego",
                leader: bool = True) -> None:
        """Insert the ego on a route through ``edges`` and hand its motion to us (no SUMO speed or lane-change control).

        Its position, angle and lane are read with the getters (libsumo) or subscribed (sumo-gui over TraCI);
        with ``leader`` its leader is followed (within :data:`LEADER_RANGE_M`), which a world without other
        vehicles does not need (:meth:`subscribe_leader` adds it later).
        """
        sumo = self._sumo
        route_id = "dobdrive_ego_route"
        try:
            sumo.route.add(route_id, list(edges))
            sumo.vehicle.add(vehID=self.EGO, routeID=route_id, typeID=type_id, depart="now",
                             departLane=str(lane_index), departPos=f"{front_position_m:.4f}",
                             departSpeed=f"{speed_mps:.4f}")
        except Exception as exc:  # noqa: BLE001
            raise SumoError(f"route: cannot insert the ego on {edges[0]} lane {lane_index}: {_last_line(exc)}") from None
        sumo.vehicle.setSpeedMode(self.EGO, 0)
        sumo.vehicle.setLaneChangeMode(self.EGO, 0)
        k = self._k
        self._ego_vars = (k.VAR_POSITION, k.VAR_ANGLE, k.VAR_LANE_ID)
        for _ in range(INSERT_WAIT_STEPS):  # SUMO retries an insertion that is blocked (a car at the spot)
            self.step()
            if self.EGO in sumo.vehicle.getIDList():
                break
        else:
            raise SumoError(f"route: the ego could not be inserted on {edges[0]} lane {lane_index} within "
                            f"{INSERT_WAIT_STEPS} steps (the spot stays occupied)")
        if self.gui:  # over TraCI one subscription read beats three round trips; in-process, the getters are cheaper
            sumo.vehicle.subscribe(self.EGO, self._ego_vars)
        self.leader_subscribed = False
        if leader:
            self.subscribe_leader()

    def subscribe_leader(self) -> None:
        """Follow the ego's leader (id, gap [m]) within :data:`LEADER_RANGE_M` from now on; :meth:`ego` returns it.

        Over TraCI it is subscribed.  In-process it is read with ``getLeader`` now and right after every step,
        before anything else is asked or set: where and with what SUMO computes a subscription's value (the
        same call on the same state), for a third of what the subscription and its read cost.
        """
        if self.gui:
            self._sumo.vehicle.subscribeLeader(self.EGO, LEADER_RANGE_M)
        else:
            self._leader = self._get_leader(self.EGO, dist=LEADER_RANGE_M) or NO_LEADER
        self.leader_subscribed = True

    def subscribe_traffic(self, radius_m: float = 150.0) -> None:
        """Context subscription: position, speed and angle of every vehicle within ``radius_m`` of the ego."""
        sumo = self._sumo
        k = self._k
        sumo.vehicle.subscribeContext(self.EGO, k.CMD_GET_VEHICLE_VARIABLE, radius_m,
                                      [k.VAR_POSITION, k.VAR_SPEED, k.VAR_ANGLE])

    def traffic_poses(self) -> list[tuple[str, float, float, float]]:
        """(id, front x [m], front y [m], SUMO angle [deg]) of every other vehicle in the context subscription."""
        sumo = self._sumo
        results = sumo.vehicle.getContextSubscriptionResults(self.EGO)
        k = self._k
        return [(vid, v[k.VAR_POSITION][0], v[k.VAR_POSITION][1], v[k.VAR_ANGLE])
                for vid, v in results.items() if vid != self.EGO]

    def ego(self) -> tuple[float, float, float, str, tuple]:
        """(front x [m], front y [m], SUMO angle [deg], lane id, (leader id, gap [m]); ("", -1) without a leader or
        its subscription)."""
        ego = self.EGO
        if self.gui:
            k = self._k
            result = self._results(ego)
            if not result:
                raise SumoError("ego: it is no longer in the simulation")
            position = result[k.VAR_POSITION]
            return position[0], position[1], result[k.VAR_ANGLE], result[k.VAR_LANE_ID], result.get(k.VAR_LEADER) or NO_LEADER
        try:
            x, y = self._position(ego)
            angle, lane = self._angle(ego), self._lane_id(ego)
        except Exception:  # noqa: BLE001 - libsumo's TraCIException: an unknown vehicle
            raise SumoError("ego: it is no longer in the simulation") from None
        return x, y, angle, lane, self._leader

    def speed_of(self, vehicle_id: str) -> float:
        """Speed of another vehicle [m/s]."""
        return self._sumo.vehicle.getSpeed(vehicle_id)

    def decel_of(self, vehicle_id: str) -> float:
        """The vType deceleration of a vehicle [m/s^2] (cached per vehicle)."""
        value = self._decel.get(vehicle_id)
        if value is None:
            value = self._decel[vehicle_id] = float(self._sumo.vehicle.getDecel(vehicle_id))
        return value

    def ego_accel_mps2(self) -> float:
        """The ego vType's acceleration [m/s^2]."""
        return float(self._sumo.vehicle.getAccel(self.EGO))

    def follow_speed(self, speed_mps: float, gap_m: float, leader_speed_mps: float, leader_id: str) -> float:
        """The speed SUMO's car-following model of the ego's vType chooses behind ``leader_id`` [m/s]."""
        return self._sumo.vehicle.getFollowSpeed(self.EGO, speed_mps, gap_m, leader_speed_mps,
                                                 self.decel_of(leader_id), leader_id)

    def move_ego(self, front_x_m: float, front_y_m: float, sumo_angle_deg: float) -> None:
        """Place the ego exactly (front bumper, SUMO angle); takes effect at the next step."""
        self._move_to_xy(vehID=self.EGO, edgeID="", laneIndex=-1, x=front_x_m, y=front_y_m, angle=sumo_angle_deg,
                         keepRoute=2, matchThreshold=MATCH_RADIUS_M)
        self._moved = True

    def set_ego_speed(self, speed_mps: float) -> None:
        """Tell SUMO the ego's true speed (others' car-following reads it)."""
        self._previous_speed(self.EGO, speed_mps)

    def step(self) -> None:
        """One simulation step (and the count of vehicles inserted in it, and the ego's leader if followed)."""
        self._step()
        self._moved = False
        self.departed += self._departed_number()
        if self.leader_subscribed and not self.gui:
            self._leader = self._get_leader(self.EGO, dist=LEADER_RANGE_M) or NO_LEADER

    def step_in_traffic(self, speed_mps: float) -> tuple[int, int]:
        """:meth:`step`, :meth:`set_ego_speed` and :meth:`incident_counts` in one call (a step in traffic): the
        step, the ego's true speed [m/s] told to SUMO, (vehicles colliding, vehicles starting a teleport)."""
        self._step()  # :meth:`step`'s body, inline (a call less a step)
        self._moved = False
        self.departed += self._departed_number()
        if self.leader_subscribed and not self.gui:
            self._leader = self._get_leader(self.EGO, dist=LEADER_RANGE_M) or NO_LEADER
        self._previous_speed(self.EGO, speed_mps)
        return self._colliding(), self._teleporting()

    def time_stepping(self, front_poses, speeds=None, full: bool = False) -> float:
        """Benchmark (``dobdrive bench``): CPU time [s] of one ``moveToXY`` and one step per pose.

        ``front_poses``: (front x [m], front y [m], SUMO angle [deg]) per step.
        ``full=False`` is bare libsumo stepping (the ego's subscriptions are
        dropped first); ``full=True`` makes every call the SUMO host makes per
        step (in-process): the getters, ``moveToXY``, the step, its count of
        vehicles inserted and the leader (where followed), ``setPreviousSpeed``
        (``speeds`` [m/s]) and the incident counters.
        """
        ego = self.EGO
        move, step = self._move_to_xy, self._step
        if not full:
            self._sumo.vehicle.unsubscribe(ego)
            started = time.process_time()
            for x, y, angle in front_poses:
                move(vehID=ego, edgeID="", laneIndex=-1, x=x, y=y, angle=angle, keepRoute=2,
                     matchThreshold=MATCH_RADIUS_M)
                step()
            return time.process_time() - started
        set_speed, departed, leader = self._previous_speed, self._departed_number, self._get_leader
        position, heading, lane = self._position, self._angle, self._lane_id
        colliding, teleporting = self._colliding, self._teleporting
        followed = self.leader_subscribed
        started = time.process_time()
        for (x, y, angle), speed in zip(front_poses, speeds):
            position(ego)
            heading(ego)
            lane(ego)
            move(vehID=ego, edgeID="", laneIndex=-1, x=x, y=y, angle=angle, keepRoute=2,
                 matchThreshold=MATCH_RADIUS_M)
            step()
            departed()
            if followed:
                leader(ego, dist=LEADER_RANGE_M)
            set_speed(ego, speed)
            colliding()
            teleporting()
        return time.process_time() - started

    def time_s(self) -> float:
        """Simulation time [s]."""
        return self._sumo.simulation.getTime()

    def incident_counts(self) -> tuple[int, int]:
        """(vehicles colliding, vehicles starting a teleport) in the last step (two cheap counters)."""
        return self._colliding(), self._teleporting()

    def ego_incidents(self) -> tuple[bool, bool]:
        """(collision involving the ego, teleport of the ego) in the last step."""
        sim = self._sumo.simulation
        ego = self.EGO
        return ego in sim.getCollidingVehiclesIDList(), ego in sim.getStartingTeleportIDList()

    def vehicle_count(self) -> int:
        """Vehicles in the simulation."""
        return self._sumo.vehicle.getIDCount()

    # -- sumo-gui -----------------------------------------------------------------
    def gui_follow_ego(self, zoom: float = 300.0, scheme: str = "real world") -> None:
        """sumo-gui: the view tracks the ego, drawn with one of sumo-gui's colour schemes."""
        if not self.gui:
            return
        gui = self._sumo.gui
        view = gui.DEFAULT_VIEW
        gui.setSchema(view, scheme)
        gui.trackVehicle(view, self.EGO)
        gui.setZoom(view, zoom)

    def gui_screenshot(self, path) -> None:
        """sumo-gui: save the view (the canvas as drawn, no window frame) to ``path`` (.png) when it next draws."""
        if not self.gui:
            raise SumoError("screenshot: only sumo-gui can take one (run with gui=True)")
        gui = self._sumo.gui
        gui.screenshot(gui.DEFAULT_VIEW, str(path))


def _last_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[-1] if text else type(exc).__name__
