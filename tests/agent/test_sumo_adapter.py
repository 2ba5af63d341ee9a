"""The libsumo adapter: pure conversions (round trips), and real libsumo behaviour."""

import math

import pytest

from dobdrive.agent.sumo_adapter import (
    SumoAdapter,
    SumoError,
    cg_to_front_bumper,
    cg_to_sumo_pose,
    front_bumper_to_cg,
    heading_to_sumo_deg,
    sumo_deg_to_heading,
)


@pytest.mark.parametrize("heading, sumo", [(math.pi / 2, 0.0), (0.0, 90.0), (-math.pi / 2, 180.0), (math.pi, 270.0)])
def test_heading_conventions(heading, sumo):
    assert heading_to_sumo_deg(heading) == pytest.approx(sumo)


def test_conversions_round_trip():
    for k in range(-20, 21):
        heading = k * 0.37
        back = sumo_deg_to_heading(heading_to_sumo_deg(heading))
        assert math.cos(back - heading) == pytest.approx(1.0, abs=1e-12)
        x, y = cg_to_front_bumper(12.0, -3.0, heading, 2.2)
        assert math.hypot(x - 12.0, y + 3.0) == pytest.approx(2.2)
        assert front_bumper_to_cg(x, y, heading, 2.2) == pytest.approx((12.0, -3.0))
        assert cg_to_sumo_pose(12.0, -3.0, heading, 2.2) == (x, y, heading_to_sumo_deg(heading))  # to the bit


@pytest.fixture(scope="module")
def network():
    from dobdrive.sumo_net.builder import NetworkConfig, TrafficConfig, cached_network

    return cached_network(NetworkConfig(traffic=TrafficConfig(vehicles=3)))


EDGES = [f"e{k}" for k in range(32)]


@pytest.mark.sumo
def test_move_to_xy_places_the_ego_exactly(network):
    with SumoAdapter(network.config) as adapter:
        adapter.add_ego(EDGES, 0, 5.0, 16.0)
        adapter.move_ego(499.7, 30.0, 2.5)
        adapter.step()
        x, y, angle, lane, _ = adapter.ego()
        assert (x, y, angle) == pytest.approx((499.7, 30.0, 2.5), abs=1e-9)
        assert lane.endswith("_0")


@pytest.mark.sumo
def test_one_simulation_per_process(network):
    first = SumoAdapter(network.config).start()
    try:
        with pytest.raises(SumoError, match="already running"):
            SumoAdapter(network.config).start()
        assert first.running
    finally:
        first.close()
    with SumoAdapter(network.config) as again:  # after close a new one starts
        assert again.vehicle_count() >= 0


@pytest.mark.sumo
def test_unknown_lane_and_route_are_clear_errors(network):
    with SumoAdapter(network.config) as adapter:
        with pytest.raises(SumoError, match="lane: no lane"):
            adapter.lane_shape("e0_7")
        with pytest.raises(SumoError, match="route"):
            adapter.add_ego(["no-such-edge"], 0, 5.0, 10.0)
