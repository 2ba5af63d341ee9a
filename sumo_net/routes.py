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

from dobdrive.agent.errors import NetworkError
from dobdrive.agent.road import lane_at

__all__ = ["RouteGeometry", "read_net", "route_geometry", "route_edges_from_file", "lane_outlines", "describe_network",
           "EGO_VEHICLE_CLASS", "EGO_WIDTH_M", "with_network_listing"]


@dataclass(frozen=True)
class RouteGeometry:
    """The ego lane's centre line along a route."""

    edges: tuple[str, ...]  # edge ids in driving order (one lap for a closed route)
    lane_index: int  # the start lane's index on the first edge
    closed: bool  # the last edge's lane leads to the first edge's start lane
    points: np.ndarray  # (n, 2) [m]
    spans: tuple[tuple[str, float, float], ...]  # (edge id, s_begin, s_end) of each edge's lane along ``points``
    lanes: tuple[tuple[str, float, float], ...] = ()  # (lane id, s_begin, s_end) of every lane, internal ones too
    lane_indices: tuple[int, ...] = ()  # the ego's lane index on each edge (SUMO's connections decide)

    @property
    def length_m(self) -> float:
        d = np.diff(self.points if not self.closed else np.vstack([self.points, self.points[:1]]), axis=0)
        return float(np.hypot(d[:, 0], d[:, 1]).sum())

    def lane_at(self, arc_length_m: float) -> str:
        """The id of the lane (an edge's or a junction's internal one) at arc length s along the centre line."""
        return lane_at(self.lanes, arc_length_m % self.length_m if self.closed else arc_length_m)

    def edge_at(self, arc_length_m: float) -> str:
        """The edge (or the junction, ``:id``) at arc length s."""
        lane = self.lane_at(arc_length_m)
        return lane.rpartition("_")[0] or lane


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


EGO_VEHICLE_CLASS = "passenger"  # the ego vType's SUMO vehicle class (SUMO's default)
EGO_WIDTH_M = 1.9  # the ego vType's width [m]


def _internal_chain(net, connection) -> list:
    """The internal lanes of a connection (its via chain through the junction)."""
    chain = []
    via = connection.getViaLaneID()
    while via:
        lane = net.getLane(via)
        chain.append(lane)
        nxt = [c.getViaLaneID() for c in lane.getOutgoing()]
        via = nxt[0] if nxt and nxt[0] else ""
    return chain


def _connection_to(lane, following):
    """The connection that takes ``lane`` onto edge ``following``: the same lane index when SUMO has it, else the
    nearest index; None when the lane does not lead there."""
    candidates = [c for c in lane.getOutgoing() if c.getTo() is following]
    if not candidates:
        return None
    return min(candidates, key=lambda c: (abs(c.getToLane().getIndex() - lane.getIndex()), c.getToLane().getIndex()))


def _check_vehicle_class(lane) -> None:
    if not lane.allows(EGO_VEHICLE_CLASS):
        allowed = sorted(lane.getPermissions())
        shown = ", ".join(allowed[:6]) + (", ..." if len(allowed) > 6 else "") if allowed else "none"
        raise NetworkError(f"lane: lane {lane.getID()!r} does not allow the ego's vehicle class {EGO_VEHICLE_CLASS} "
                           f"(it allows {shown})")


def _edge_objects(net, net_file, edges, lane_index: int) -> list:
    objects = []
    for edge_id in edges:
        if not net.hasEdge(edge_id):
            raise NetworkError(f"route: no edge {edge_id!r} in {Path(net_file).name}")
        edge = net.getEdge(edge_id)
        if edge.getFunction() == "internal":
            raise NetworkError(f"route: {edge_id!r} is a junction's internal edge; give normal edges only")
        objects.append(edge)
    lanes = objects[0].getLanes()
    if not 0 <= lane_index < len(lanes):
        raise NetworkError(f"lane: edge {edges[0]!r} has no lane {lane_index} (it has {len(lanes)}: 0..{len(lanes) - 1})")
    return objects


def _lane_chain(net, objects, lane_index: int) -> tuple[list, bool]:
    """The ego's lanes along the edges, by SUMO's connections: [(lane, [internal lanes to the next])], closed."""
    lane = objects[0].getLanes()[lane_index]
    chain = []
    for position, edge in enumerate(objects):
        _check_vehicle_class(lane)
        following = objects[position + 1] if position + 1 < len(objects) else None
        if following is None:
            back = _connection_to(lane, objects[0]) if len(objects) > 1 else None
            closed = back is not None and back.getToLane() is objects[0].getLanes()[lane_index]
            chain.append((lane, _internal_chain(net, back) if closed else []))
            return chain, closed
        if following not in edge.getOutgoing():
            raise NetworkError(f"route: edge {edge.getID()!r} does not lead to {following.getID()!r} (not connected)")
        connection = _connection_to(lane, following)
        if connection is None:
            leading = sorted(str(c.getFromLane().getIndex()) for c in edge.getOutgoing()[following])
            raise NetworkError(f"lane: lane {lane.getID()!r} does not lead to edge {following.getID()!r} (the lanes of "
                               f"{edge.getID()!r} that do: {', '.join(dict.fromkeys(leading))})")
        internal = _internal_chain(net, connection)
        for via in internal:
            _check_vehicle_class(via)
        chain.append((lane, internal))
        lane = connection.getToLane()
    raise AssertionError("unreachable")  # pragma: no cover


def route_geometry(net_file, edges, lane_index: int = 0) -> RouteGeometry:
    """The ego's lane centre line along ``edges``, from lane ``lane_index`` of the first edge along SUMO's lane
    connections (the lane index may change from edge to edge), through the junctions' internal lanes.

    Checked: every edge exists and leads to the next, the start lane exists, the lane has a connection onto the
    next edge, and the ego's vehicle class may use every lane.  A route whose last edge's lane leads back to the
    start lane is closed (a loop).  Raises :class:`NetworkError` with one line naming the edge or lane at fault.
    """
    net = read_net(net_file)
    edges = tuple(edges)
    try:
        if not edges:
            raise NetworkError("route: needs at least one edge")
        objects = _edge_objects(net, net_file, edges, lane_index)
        chain, closed = _lane_chain(net, objects, int(lane_index))
    except NetworkError as exc:
        raise with_network_listing(exc, net_file) from None
    pieces, spans, lanes = [], [], []
    s = 0.0
    for lane, internal in chain:
        begin = s
        for piece in [lane, *internal]:
            shape = np.asarray(piece.getShape(), dtype=float)
            start = s
            s += _length(shape, pieces)
            pieces.append(shape)
            lanes.append((piece.getID(), start, s))
            if piece is lane:
                spans.append((lane.getEdge().getID(), begin, s))
    points = np.vstack(pieces)
    keep = np.r_[True, np.hypot(*np.diff(points, axis=0).T) > 1e-6]
    points = points[keep]
    if closed and np.hypot(*(points[-1] - points[0])) < 1e-6:
        points = points[:-1]
    return RouteGeometry(edges, int(lane_index), bool(closed), points, tuple(spans), tuple(lanes),
                         tuple(lane.getIndex() for lane, _ in chain))


def _length(shape: np.ndarray, pieces: list) -> float:
    """Length a shape adds to the polyline (from the previous piece's last point)."""
    if pieces:
        shape = np.vstack([pieces[-1][-1:], shape])
    d = np.diff(shape, axis=0)
    return float(np.hypot(d[:, 0], d[:, 1]).sum())


def with_network_listing(error: NetworkError, net_file) -> NetworkError:
    """The same error, with the network's edges (their lanes, where they lead) as its details."""
    if error.details:
        return error
    lines = describe_network(net_file, limit=40)
    details = f"  edges of {Path(net_file).name} (lane indices; where they lead [from lane>to lane]):\n" + \
        "\n".join(f"    {line}" for line in lines)
    return NetworkError(str(error), details=details)


def lane_outlines(net_file) -> list[tuple[np.ndarray, float]]:
    """(centre line (n, 2) [m], width [m]) of every lane of the network, junctions' internal lanes included."""
    net = read_net(net_file)
    return [(np.asarray(lane.getShape(), dtype=float), float(lane.getWidth()))
            for edge in net.getEdges(withInternal=True) for lane in edge.getLanes()]


def describe_network(net_file, limit: int = 60) -> list[str]:
    """One line per normal edge: its lanes (index, length, whether the ego may use it) and the edges it leads to."""
    net = read_net(net_file)
    edges = [e for e in net.getEdges() if e.getFunction() != "internal"]
    lines = []
    for edge in edges[:limit]:
        lanes = ", ".join(f"{lane.getIndex()}{'' if lane.allows(EGO_VEHICLE_CLASS) else ' (no ' + EGO_VEHICLE_CLASS + ')'}"
                          for lane in edge.getLanes())
        following = []
        for target, connections in edge.getOutgoing().items():
            pairs = sorted({(c.getFromLane().getIndex(), c.getToLane().getIndex()) for c in connections})
            following.append(f"{target.getID()} [{' '.join(f'{a}>{b}' for a, b in pairs)}]")
        leads = ", ".join(following) if following else "nowhere"
        lines.append(f"{edge.getID()}: {len(edge.getLanes())} lane(s) ({lanes}), {edge.getLength():.1f} m -> {leads}")
    if len(edges) > limit:
        lines.append(f"... and {len(edges) - limit} more edges")
    return lines
