"""SUMO hosts the run: the ego drives the loop in real traffic, stepped through libsumo.

The one deterministic loop, every sample:

1. measure  - the ego's pose from SUMO (subscription), front bumper -> CG, projected
   on the ego lane's centre line: arc length s, lateral offset e and heading
   error dpsi; y = e + l_s sin(dpsi) (the deviation at the preview distance, as
   in eq. 1); the crosswind of the zone polygon that contains the CG; the leader.
2. control  - the controller (through the CAN delay lines).
3. integrate - the lateral plant (nonlinear global single track, or the linear
   path-frame plant) with matrices for the current speed cell; the longitudinal
   speed from the ACC.
4. move     - ``moveToXY(..., keepRoute=2)`` with the new front-bumper pose.
5. step     - ``simulation.step()``, then ``setPreviousSpeed`` with the true speed.
6. record   - plain lists, handed over at the end.

ACC (ours, documented): the intelligent driver model with v0 = the scenario's
speed, T = 1.5 s, s0 = 4 m, a = 1.5 m/s^2, b = 2 m/s^2, on SUMO's leader gap.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from agent.delay import CurvatureTable
from agent.filters import DelayLine
from agent.geometry import PolylineTrack, ZoneSet, wrap_angle
from agent.params import get_param_set
from agent.path import EllipsePath
from agent.sim import LoopTrace
from agent.sumo_adapter import (
    SumoAdapter,
    cg_to_front_bumper,
    front_bumper_to_cg,
    heading_to_sumo_deg,
    sumo_deg_to_heading,
)
from agent.world_plant import GlobalSingleTrack, ScheduledPathFramePlant, SpeedGrid
from scenarios.config import Scenario, ScenarioError
from sumo_net.builder import (
    EGO_ROUTE_ID,
    NetworkConfig,
    NetworkError,
    TrafficConfig,
    cached_network,
    ego_lane_polyline,
    read_network,
)

IDM = {"time_gap_s": 1.5, "min_gap_m": 4.0, "accel_mps2": 1.5, "decel_mps2": 2.0}
EGO_MIN_GAP_M = 2.0  # the ego vType's minGap (SUMO's leader gap excludes it)
SLOWED_FRACTION_OF_SET_SPEED = 0.98
OFF_ROAD_CONFIRM_STEPS = 10  # samples without a lane (0.1 s) that count as leaving the road
LEAD_IN_S = 20.0  # steady-state start: seconds driven in the world before the recording begins


def network_config(scenario: Scenario) -> NetworkConfig:
    """The SUMO network a scenario needs (ellipse, zones, traffic)."""
    if scenario.path_kind != "ellipse":
        raise ScenarioError("host: SUMO hosts the ellipse only (path.kind = 'ellipse')")
    return NetworkConfig(
        semi_axis_x_m=scenario.semi_axis_x_m,
        semi_axis_y_m=scenario.semi_axis_y_m,
        crosswind=tuple(scenario.crosswind),
        lanes=int(scenario.lanes),
        ego_lane=int(scenario.ego_lane),
        traffic=TrafficConfig(
            vehicles=int(scenario.traffic_vehicles),
            speed_min_kmh=scenario.traffic_speed_min_kmh,
            speed_max_kmh=scenario.traffic_speed_max_kmh,
            seed=int(scenario.traffic_seed),
        ),
    )


def idm_acceleration(speed: float, set_speed: float, gap_m: float | None, leader_speed: float) -> float:
    """Intelligent driver model [m/s^2]; ``gap_m`` None: free road."""
    a, b = IDM["accel_mps2"], IDM["decel_mps2"]
    free = 1.0 - (speed / set_speed) ** 4
    if gap_m is None:
        return a * free
    desired = IDM["min_gap_m"] + speed * IDM["time_gap_s"] + speed * (speed - leader_speed) / (2.0 * math.sqrt(a * b))
    return a * (free - (max(desired, 0.0) / max(gap_m, 0.1)) ** 2)


def run_case_sumo(scenario: Scenario, controller_name: str | None = None, plant_kind: str | None = None,
                  net_files=None, traffic_every: int = 0):
    """Run one case with SUMO hosting the ego; returns a :class:`scenarios.api.CaseResult`.

    ``traffic_every`` > 0 records every other vehicle's pose every that many
    samples (for recordings), in ``trace.extra["traffic"]``.  Ctrl-C ends the
    run cleanly: the samples so far are returned with the event "interrupted".
    """
    from scenarios.api import CaseResult, build_case, make_actuator_delay, schedule_controller, steady_start, summarise

    wall0 = time.perf_counter()
    plant_kind = plant_kind or scenario.plant
    if plant_kind == "auto":
        plant_kind = "nonlinear"
    params = get_param_set(scenario.params)
    dt = scenario.sample_time_s
    if abs(dt - 0.01) > 1e-12:
        raise ScenarioError("sample_time_s: SUMO hosting uses the network's step length 0.01 s")
    try:
        config = network_config(scenario)
    except NetworkError as exc:
        raise ScenarioError(str(exc)) from None
    files = read_network(net_files, expect=config) if net_files else cached_network(config)
    setup = build_case(scenario, controller_name)
    controller = setup.controller
    actuator = make_actuator_delay(scenario)
    sensor = DelayLine(scenario.sensor_delay_steps)

    path = EllipsePath(scenario.semi_axis_x_m, scenario.semi_axis_y_m)
    # start state (path frame), as without SUMO; a steady-state start also drives the
    # last LEAD_IN_S before the start point in the world (not recorded), so that the
    # hand-over from the warm-up model to the world has settled at t = 0
    lead = int(round(LEAD_IN_S / dt)) if scenario.start == "steady-state" else 0
    s_start = -lead * dt * scenario.speed_mps
    if scenario.start == "steady-state":
        lead_setup = replace(setup, arc_length_m=np.array([s_start]),
                             curvature_1pm=np.asarray(path.curvature_at(np.array([s_start]))))
        path_state, start_note = steady_start(lead_setup, actuator, sensor)
        start_note += f", then {LEAD_IN_S:g} s in the world before t = 0"
    else:
        controller.reset()
        path_state, start_note = (0.0, 0.0, 0.0, 0.0), "rest"
    beta0, r0, dpsi0, y0 = (float(v) for v in path_state)

    ego_lane = int(scenario.ego_lane)
    track = PolylineTrack(ego_lane_polyline(files.net, ego_lane))
    origin_s = track.project(scenario.semi_axis_x_m, 0.0)[0]
    lap = track.length_m
    ls = params.preview_distance_m
    cg_to_front = params.cg_to_front_axle_m + 0.9  # front overhang 0.9 m (vType length 4.9 m)
    set_speed = scenario.speed_mps
    grid = SpeedGrid(set_speed)
    schedule_controller(controller, scenario, SpeedGrid(set_speed, ratio=0.02, min_mps=5.0))
    steps = scenario.steps
    limit = scenario.divergence_limit_m

    # initial CG pose from the path-frame state: e = y - l_s sin(dpsi)
    e0 = y0 - ls * math.sin(dpsi0)
    x0, yy0, tangent0 = track.pose_at(origin_s + s_start, e0)
    heading0 = tangent0 + dpsi0
    if plant_kind == "nonlinear":
        plant = GlobalSingleTrack(params, scenario.mass_kg, grid, dt, scenario.wind_arm_m, scenario.friction)
        plant.reset(x0, yy0, heading0, beta0, r0)
    elif plant_kind == "linear":
        road = CurvatureTable(path, spacing_m=0.01)  # the linear plant's curvature input (only it needs one)
        plant = ScheduledPathFramePlant(params, scenario.mass_kg, grid, dt, scenario.wind_arm_m, scenario.friction)
        plant.state = [beta0, r0, dpsi0, y0]
    else:
        raise ScenarioError(f"plant: unknown plant {plant_kind!r} (allowed: linear, nonlinear)")

    adapter = SumoAdapter(files.config, sublane_resolution_m=scenario.sublane_resolution_m or None)
    adapter.start()
    try:
        start_on_track = (origin_s + s_start) % lap
        edge_length = lap / config.edges
        edge = min(int(start_on_track // edge_length), config.edges - 1)
        depart = min(max(start_on_track - edge * edge_length + cg_to_front, 1.0), edge_length - 1.0)
        adapter.add_ego(EGO_ROUTE_ID if edge == 0 else f"{EGO_ROUTE_ID}{edge}", ego_lane, depart, set_speed)
        zones = ZoneSet([{"id": p["id"], "shape": p["shape"], "force_n": float(p["params"]["force_n"] or 0.0)}
                         for p in adapter.polygons("crosswind")])
        if len(zones) != len(scenario.crosswind):
            raise ScenarioError(f"crosswind: the network has {len(zones)} zone polygons, the scenario {len(scenario.crosswind)}")
        fx, fy = cg_to_front_bumper(x0, yy0, heading0, cg_to_front)
        adapter.move_ego(fx, fy, heading_to_sumo_deg(heading0))
        adapter.step()
        adapter.set_ego_speed(set_speed)

        y_log, u_log, cmd_log, est_log, dly_log = [], [], [], [], []
        s_log, v_log, wind_log, xs_log, ys_log, hd_log, r_log = [], [], [], [], [], [], []
        traffic_log = []
        if traffic_every:
            adapter.subscribe_traffic(radius_m=10_000.0)
        unstable_at = None
        event = None
        lane_violations = 0
        lane_dropouts = 0  # single-step "no lane" readings at junctions (not leaving the road)
        off_road_steps = 0
        off_road_since = None
        collisions = 0
        teleports = 0
        slowed = 0
        speed = set_speed
        s_linear = s_start  # arc length of the CG for the linear plant
        t_loop = time.perf_counter()
        try:
            for step in range(lead + steps):
                k = step - lead  # sample index of the recording (negative during the lead-in)
                # 1. measure
                front_x, front_y, angle_deg, lane_id, (leader_id, leader_gap) = adapter.ego()
                heading = sumo_deg_to_heading(angle_deg)
                cg_x, cg_y = front_bumper_to_cg(front_x, front_y, heading, cg_to_front)
                s_track, lateral, tangent = track.project(cg_x, cg_y)
                dpsi = wrap_angle(heading - tangent)
                y_meas = lateral + ls * math.sin(dpsi)
                s_meas = (s_track - origin_s) % lap
                if not (abs(y_meas) <= limit and math.isfinite(y_meas)):
                    unstable_at = max(k, 0) * dt
                    break
                if lane_id == "":
                    # SUMO maps a vehicle placed by moveToXY onto no lane for a single step when it passes
                    # from a continuation junction's (near zero-length) internal lane to the next edge
                    # (found by a sweep: 55 km/h, 2400 kg, PD, at the end of edge e0; cf. SUMO issue #7459).
                    # Only a lane-less stretch of OFF_ROAD_CONFIRM_STEPS samples is leaving the road.
                    if off_road_steps == 0:
                        off_road_since = (k, cg_x, cg_y)
                    off_road_steps += 1
                    if off_road_steps >= OFF_ROAD_CONFIRM_STEPS:
                        k0, x0_off, y0_off = off_road_since
                        event = f"left the road at t = {k0 * dt:.2f} s, (x, y) = ({x0_off:.1f}, {y0_off:.1f}) m"
                        break
                else:
                    if off_road_steps:
                        lane_dropouts += 1
                    off_road_steps = 0
                    if not lane_id.endswith(f"_{ego_lane}"):
                        lane_violations += 1
                wind = zones.force_at(cg_x, cg_y) if len(zones) else 0.0
                # 2. control
                y_sensed, s_sensed = sensor.step((y_meas, s_meas))
                controller.schedule_speed(speed)
                command = controller.step(y_sensed, 0.0, s_sensed)
                steering = actuator.step(command)
                # longitudinal: ACC on the leader in our lane
                if leader_id and 0.0 <= leader_gap < 150.0:
                    accel = idm_acceleration(speed, set_speed, leader_gap + EGO_MIN_GAP_M, adapter.speed_of(leader_id))
                else:
                    accel = idm_acceleration(speed, set_speed, None, 0.0)
                next_speed = max(0.0, speed + accel * dt)
                if k >= 0 and speed < SLOWED_FRACTION_OF_SET_SPEED * set_speed:
                    slowed += 1
                # 3. integrate
                if plant_kind == "nonlinear":
                    plant.step(steering, wind, max(speed, 0.1), next_speed)
                    new_x, new_y, new_heading = plant.x, plant.y, plant.heading
                else:
                    rho = road.at(s_linear)
                    plant.step(steering, rho, wind, max(speed, 0.1))
                    s_linear += 0.5 * (speed + next_speed) * dt
                    beta, r, dp, yy = plant.state
                    e = yy - ls * math.sin(dp)
                    px, py, tan = track.pose_at(origin_s + s_linear, e)
                    new_x, new_y, new_heading = px, py, tan + dp
                # 4. move, 5. step
                fx, fy = cg_to_front_bumper(new_x, new_y, new_heading, cg_to_front)
                adapter.move_ego(fx, fy, heading_to_sumo_deg(new_heading))
                adapter.step()
                adapter.set_ego_speed(next_speed)
                collided, teleported = adapter.ego_incidents()
                collisions += collided
                teleports += teleported
                # 6. record
                if k < 0:
                    speed = next_speed
                    continue
                y_log.append(y_meas)
                u_log.append(steering)
                cmd_log.append(command)
                est_log.append(controller.estimate)
                dly_log.append(controller.delay_estimate_s)
                s_log.append(s_meas)
                v_log.append(speed)
                wind_log.append(wind)
                xs_log.append(cg_x)
                ys_log.append(cg_y)
                hd_log.append(heading)
                r_log.append(plant.yaw_rate if plant_kind == "nonlinear" else plant.state[1])
                if traffic_every and k % traffic_every == 0:
                    traffic_log.append((k, adapter.traffic_poses()))
                speed = next_speed
        except KeyboardInterrupt:
            event = f"interrupted at t = {len(y_log) * dt:.2f} s"
        loop_wall = time.perf_counter() - t_loop
    finally:
        adapter.close()

    n = len(y_log)
    trace = LoopTrace(
        time_s=np.arange(n) * dt,
        lateral_deviation_m=np.asarray(y_log),
        steering_rad=np.asarray(u_log),
        command_rad=np.asarray(cmd_log),
        observer_estimate=np.asarray(est_log),
        delay_estimate_s=np.asarray(dly_log),
        curvature_1pm=path.curvature_at(np.asarray(s_log)) if n else np.zeros(0),
        wind_force_n=np.asarray(wind_log),
        states=np.asarray([xs_log, ys_log, hd_log]).reshape(3, n),
        stable=unstable_at is None and event is None,
        unstable_at_s=unstable_at,
        wall_s=loop_wall,
        steps_planned=steps,
        extra={"speed_mps": np.asarray(v_log), "yaw_rate_rps": np.asarray(r_log), "traffic": traffic_log,
               "world_pose": np.asarray([xs_log, ys_log, hd_log]).reshape(3, n), "net_folder": str(files.folder)},
    )
    summary = summarise(
        scenario, setup.controller_name, trace, start_note=start_note, wall_s=time.perf_counter() - wall0,
        host="sumo", plant=plant_kind, wind_force_n=trace.wind_force_n,
        unstable_at_s=unstable_at if unstable_at is not None else (n * dt if event else None), event=event,
        background_vehicles=int(scenario.traffic_vehicles), collisions=collisions, teleports=teleports,
        lane_violations=lane_violations, lane_dropouts=lane_dropouts, slowed_fraction=slowed / n if n else 0.0,
        min_speed_kmh=float(np.min(trace.extra["speed_mps"]) * 3.6) if n else None,
        lane_error_m=files.max_lane_error_m,
    )
    return CaseResult(scenario, setup.controller_name, trace, np.asarray(s_log), summary)
