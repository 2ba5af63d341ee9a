"""How a :class:`dobdrive.agent.geometry.PolylineTrack` bends its polyline into a road (the method is that
module's docstring): the vertex tangents' local least-squares fit, every segment's end tangents within the
tolerance, the kinks where no tangent fits, and the preview's table of the kinks' turns spread over their windows.

Set-up only, once per track; the per-step projection is :mod:`dobdrive.agent.geometry`'s.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["fitted_tangents", "end_tangents", "kink_half_widths", "spread_table", "wrap_angle", "TANGENT_WINDOW_M",
           "KINK_SPREAD_MAX_M"]

TANGENT_WINDOW_M = 4.0  # half-width of the vertex tangents' least-squares fit [m]
_TANGENT_MAX_NEIGHBOURS = 8  # per side, at most
_MAX_BEND_RAD = 0.25  # an end tangent's angle from its chord, at most (the cubic's small-slope reading)
KINK_SPREAD_MAX_M = 5.0  # the preview spreads a kink's turn over at most this half-width [m]
_KINK_SPREAD_MIN_M = 0.25
_KINK_MIN_RAD = 1e-12


def fitted_tangents(points: np.ndarray, s0: np.ndarray, length: float, closed: bool
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Heading of the local cubic (or, with three vertices, quadratic) least-squares fit of (x(s), y(s)) at every
    vertex (vectorised).

    Parameters
    ----------
    points : ndarray, shape (n, 2)
        The vertices [m].
    s0 : ndarray, shape (n,)
        Their arc lengths [m].
    length : float
        The track's length [m] (a loop's lap).
    closed : bool
        True for a loop (the window wraps round).

    Returns
    -------
    heading : ndarray, shape (n,)
        The fitted tangent's heading at every vertex [rad] (undefined where not ``solvable``).
    solvable : ndarray of bool, shape (n,)
        True where at least three vertices are in the window.
    """
    n = len(points)
    offsets = np.arange(-_TANGENT_MAX_NEIGHBOURS, _TANGENT_MAX_NEIGHBOURS + 1)
    index = np.arange(n)[:, None] + offsets[None, :]
    if closed:
        wrapped = np.mod(index, n)
        ds = s0[wrapped] - s0[:, None] + length * np.floor_divide(index, n)
        valid = np.ones_like(ds, dtype=bool)
        index = wrapped
    else:
        valid = (index >= 0) & (index < n)
        index = np.clip(index, 0, n - 1)
        ds = s0[index] - s0[:, None]
    weight = (valid & (np.abs(ds) <= TANGENT_WINDOW_M)).astype(float)
    # at least the immediate neighbours, however far they are
    near = (np.abs(offsets) <= 1)[None, :] & valid
    weight = np.maximum(weight, near.astype(float))
    dx = points[index, 0] - points[:, None, 0]
    dy = points[index, 1] - points[:, None, 1]
    count = weight.sum(axis=1)
    heading = np.empty(n)
    # a cubic where four or more vertices are in the window (its tangent is not biased by the curvature's change
    # along the window, as a quadratic's is: 2.4 mrad on the double lane change sampled every 0.25 m), else a quadratic
    for degree, rows in ((3, count >= 4), (2, count == 3)):
        if not np.any(rows):
            continue
        basis = np.stack([ds[rows] ** k for k in range(degree + 1)], axis=-1)  # (rows, k, degree + 1)
        w = weight[rows]
        normal = np.einsum("nki,nk,nkj->nij", basis, w, basis) + 1e-12 * np.eye(degree + 1)
        cx = np.linalg.solve(normal, np.einsum("nki,nk,nk->ni", basis, w, dx[rows])[..., None])[..., 0]
        cy = np.linalg.solve(normal, np.einsum("nki,nk,nk->ni", basis, w, dy[rows])[..., None])[..., 0]
        heading[rows] = np.arctan2(cy[:, 1], cx[:, 1])
    solvable = count >= 3
    return heading, solvable


def wrap_angle(angle_rad: float) -> float:
    """Angle wrapped onto (-pi, pi]."""
    return math.atan2(math.sin(angle_rad), math.cos(angle_rad))


def end_tangents(chord: list, lengths: list, fitted: np.ndarray, solvable: np.ndarray, closed: bool,
                 tolerance_m: float) -> tuple[list, list, list]:
    """The end tangents of every segment (as angles from its chord) and the kinks between them.

    Parameters
    ----------
    chord, lengths : list of float
        Every segment's chord heading [rad] and length [m].
    fitted, solvable : ndarray
        :func:`fitted_tangents` at every vertex.
    closed : bool
        True for a loop.
    tolerance_m : float
        How far a segment may leave its chord [m].

    Returns
    -------
    start, end : list of float
        a0 and a1 of every segment: its tangent at its first and at its last vertex, from its chord [rad].
    kinks : list of (int, float)
        (vertex index, turn [rad]) of every kink, in vertex order.
    """
    n = len(chord)
    # the largest end-tangent angle from each segment's chord that keeps it within the tolerance [rad]
    allowance = [min(27.0 * tolerance_m / (8.0 * length), _MAX_BEND_RAD) for length in lengths]
    start = [0.0] * n  # a0: the tangent at the segment's first vertex, from its chord
    end = [0.0] * n  # a1: at its last vertex
    kinks = []  # (vertex index, turn [rad])
    for v in range(n if closed else n + 1):
        fit = float(fitted[v]) if solvable[v] else None
        if not closed and v == 0:  # an open end: one segment to satisfy
            start[0] = _open_end_bend(fit, chord[0], allowance[0])
            continue
        if v == n:
            end[n - 1] = _open_end_bend(fit, chord[n - 1], allowance[n - 1])
            continue
        before, after = (v - 1) % n, v
        turn = wrap_angle(chord[after] - chord[before])
        relative = _vertex_bend(turn, fit, chord[before], allowance[before], allowance[after])
        if relative is None:
            if abs(turn) > _KINK_MIN_RAD:
                kinks.append((v, turn))
            continue  # both segments end straight at a kink
        end[before] = relative
        start[after] = relative - turn
    return start, end, kinks


def _open_end_bend(fit: float | None, chord: float, allowance: float) -> float:
    """The end tangent at an open end from its segment's chord [rad]: the fitted one, clamped (0: none)."""
    return 0.0 if fit is None else _clamp(wrap_angle(fit - chord), allowance)


def _vertex_bend(turn: float, fit: float | None, chord_before: float, a_before: float, a_after: float
                 ) -> float | None:
    """The tangent at a vertex as its angle from the chord of the segment that ends there [rad], or None where no
    tangent keeps both segments within their allowances (a kink).

    Parameters
    ----------
    turn : float
        The vertex's turn, from the chord of the segment before to that of the one after [rad].
    fit : float or None
        The fitted tangent's heading [rad] (None: too few vertices for a fit; the turn is split evenly).
    chord_before : float
        The chord heading of the segment before [rad].
    a_before, a_after : float
        The segments' allowances: their largest end-tangent angles from their chords [rad].
    """
    if abs(turn) > a_before + a_after:
        return None
    low, high = max(-a_before, turn - a_after), min(a_before, turn + a_after)
    relative = turn / 2.0 if fit is None else wrap_angle(fit - chord_before)
    if not low <= relative <= high:
        # a segment that cannot follow the fitted tangent stays straight at this end (a long straight
        # beside a finely sampled curve), the other one takes the vertex's turn
        binding_before = (relative > high and high == a_before) or (relative < low and low == -a_before)
        relative = 0.0 if binding_before else turn
    return min(max(relative, low), high)


def _clamp(value: float, bound: float) -> float:
    return min(max(value, -bound), bound)


def kink_half_widths(kinks: list, lengths: list, closed: bool) -> list:
    """The half-width of the window the preview spreads each kink's turn over [m]: half the shorter segment beside
    it, within [``_KINK_SPREAD_MIN_M``, ``KINK_SPREAD_MAX_M``].

    Parameters
    ----------
    kinks : list of (int, float)
        (vertex index, turn [rad]) of every kink.
    lengths : list of float
        Every segment's length [m].
    closed : bool
        True for a loop.
    """
    n = len(lengths)
    half = []
    for v, _ in kinks:
        neighbours = [lengths[(v - 1) % n]] if (closed or v > 0) else []
        neighbours += [lengths[v % n]] if (closed or v < n) else []
        half.append(min(max(0.5 * min(neighbours), _KINK_SPREAD_MIN_M), KINK_SPREAD_MAX_M))
    return half


def spread_table(kink_s: list, kink_turn: list, half: list, length_m: float, closed: bool) -> tuple[list, list]:
    """The previewed curvature of the kinks as a step function of arc length: (edges [m], values [1/m]).

    Each kink's turn [rad] is spread evenly over [s - half width, s + half width] (on a loop also a lap before
    and after); ``values[j]`` holds from ``edges[j]`` to the next edge (0 before the first).
    """
    events = []
    for s_kink, turn, width in zip(kink_s, kink_turn, half):
        value = turn / (2.0 * width)
        for shift in ((0.0, length_m, -length_m) if closed else (0.0,)):
            events += [(s_kink - width + shift, value), (s_kink + width + shift, -value)]
    events.sort()
    running, values = 0.0, []
    for _, delta in events:
        running += delta
        values.append(running if abs(running) > 1e-15 else 0.0)
        running = values[-1]
    return [e for e, _ in events], values
