"""Your own SUMO network: a route on it as the road, its traffic, and OpenDRIVE import."""

from __future__ import annotations

__all__ = ["scenario_route", "scenario_sumocfg", "import_opendrive"]


def scenario_route(scenario):
    raise NotImplementedError


def scenario_sumocfg(scenario, route, progress=None):
    raise NotImplementedError


def import_opendrive(xodr, out):
    raise NotImplementedError
