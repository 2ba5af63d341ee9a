"""Routes on a SUMO network: checked edge by edge, and their lane centre line as one polyline.

:func:`route_geometry` reads a network once (sumolib) and returns the ego
lane's centre line through every edge of a route and the junctions' internal
lanes between them, with each edge's span along it.  This polyline is the road
of a ``path.kind = "sumo"`` scenario for every host, and the line the SUMO host
measures the ego against.
"""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from agent.errors import NetworkError

__all__ = ["RouteGeometry", "read_net", "route_geometry", "route_edges_from_file"]


@dataclass(frozen=True)
class RouteGeometry:
    """The ego lane's centre line along a route."""

    edges: tuple[str, ...]  # edge ids in driving order (one lap for a closed route)
    lane_index: int
    closed: bool  # the last edge leads to the first
    points: np.ndarray  # (n, 2) [m]
    spans: tuple[tuple[str, float, float], ...]  # (edge id, s_begin, s_end) of each edge's lane along ``points``

    @property
    def length_m(self) -> float:
        d = np.diff(self.points if not self.closed else np.vstack([self.points, self.points[:1]]), axis=0)
        return float(np.hypot(d[:, 0], d[:, 1]).sum())


@lru_cache(maxsize=4)
def _read_net_cached(path: str, mtime_ns: int):
    import sumolib

    return sumolib.net.readNet(path, withInternal=True)


def read_net(net_file):
    """The network of a ``.net.xml`` (sumolib); :class:`NetworkError` (one line) if it is not one."""
    path = Path(net_file)
    if not path.is_file():
        raise NetworkError(f"net_file: no file {str(path)!r}")
    try:
        with open(path, "rb") as handle:
            head = handle.read(4096)
    except OSError as exc:
        raise NetworkError(f"net_file: cannot read {str(path)!r} ({exc.strerror})") from None
    if b"<net" not in head:
        raise NetworkError(f"net_file: {str(path)!r} is not a SUMO network (no <net> element; "
                           "convert OpenStreetMap or OpenDRIVE with netconvert, or dobdrive net import)")
    try:
        return _read_net_cached(str(path.resolve()), path.stat().st_mtime_ns)
    except Exception as exc:  # noqa: BLE001 - sumolib raises whatever the XML parser raises
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise NetworkError(f"net_file: cannot read {str(path)!r} as a SUMO network ({message})") from None


def route_edges_from_file(route_file, route_id: str) -> tuple[str, ...]:
    """The edges of route ``route_id`` in a ``.rou.xml`` (a ``<route id=...>`` or a vehicle's inline route)."""
    path = Path(route_file)
    try:
        root = ElementTree.parse(path).getroot()
    except (OSError, ElementTree.ParseError) as exc:
        raise NetworkError(f"route_file: cannot read {str(path)!r} ({exc})") from None
    for element in root.iter("route"):
        if element.get("id") == route_id and element.get("edges"):
            return tuple(element.get("edges").split())
    raise NetworkError(f"route: no route {route_id!r} in {path.name}")


def _internal_chain(net, from_lane, to_lane) -> list:
    """The internal lanes between two normal lanes (a connection's via chain)."""
    for connection in from_lane.getOutgoing():
        if connection.getToLane() is not to_lane:
            continue
        chain = []
        via = connection.getViaLaneID()
        while via:
            lane = net.getLane(via)
            chain.append(lane)
            nxt = [c.getViaLaneID() for c in lane.getOutgoing()]
            via = nxt[0] if nxt and nxt[0] else ""
        return chain
    return None


def route_geometry(net_file, edges, lane_index: int = 0) -> RouteGeometry:
    """The lane centre line along ``edges`` (checked: every edge exists, has the lane, and leads to the next).

    A route whose last edge leads to its first is closed (a loop).  Raises
    :class:`NetworkError` with one line naming the edge or lane at fault.
    """
    net = read_net(net_file)
    edges = tuple(edges)
    if not edges:
        raise NetworkError("route: needs at least one edge")
    objects = []
    for edge_id in edges:
        if not net.hasEdge(edge_id):
            raise NetworkError(f"route: no edge {edge_id!r} in {Path(net_file).name}")
        edge = net.getEdge(edge_id)
        if edge.getFunction() == "internal":
            raise NetworkError(f"route: {edge_id!r} is a junction's internal edge; give normal edges only")
        lanes = edge.getLanes()
        if not 0 <= lane_index < len(lanes):
            raise NetworkError(f"lane: edge {edge_id!r} has no lane {lane_index} (it has {len(lanes)}: 0..{len(lanes) - 1})")
        objects.append(edge)
    pieces = []
    spans = []
    s = 0.0
    closed = len(edges) > 1 and objects[0] in objects[-1].getOutgoing()
    pairs = list(zip(objects, objects[1:] + [objects[0] if closed else None]))
    for edge, following in pairs:
        lane = edge.getLanes()[lane_index]
        shape = np.asarray(lane.getShape(), dtype=float)
        begin = s
        s += _length(shape, pieces)
        pieces.append(shape)
        spans.append((edge.getID(), begin, s))
        if following is None:
            continue
        if following not in edge.getOutgoing():
            raise NetworkError(f"route: edge {edge.getID()!r} does not lead to {following.getID()!r} (not connected)")
        chain = _internal_chain(net, lane, following.getLanes()[lane_index])
        if chain is None:
            raise NetworkError(f"lane: no connection from lane {lane.getID()!r} to lane {following.getLanes()[lane_index].getID()!r}")
        for internal in chain:
            shape = np.asarray(internal.getShape(), dtype=float)
            s += _length(shape, pieces)
            pieces.append(shape)
    points = np.vstack(pieces)
    keep = np.r_[True, np.hypot(*np.diff(points, axis=0).T) > 1e-6]
    points = points[keep]
    if closed and np.hypot(*(points[-1] - points[0])) < 1e-6:
        points = points[:-1]
    return RouteGeometry(edges, int(lane_index), bool(closed), points, tuple(spans))


def _length(shape: np.ndarray, pieces: list) -> float:
    """Length a shape adds to the polyline (from the previous piece's last point)."""
    if pieces:
        shape = np.vstack([pieces[-1][-1:], shape])
    d = np.diff(shape, axis=0)
    return float(np.hypot(d[:, 0], d[:, 1]).sum())
