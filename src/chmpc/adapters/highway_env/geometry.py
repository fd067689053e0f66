"""Geometry on highway-env's roads: a vehicle's route as a path with arc length, where two paths
cross, and the gap between two cars' rectangles.

A :class:`RoutePath` samples the centre lines of a route's lanes (``lane.position(s, 0)``) every
``step`` metres into one polyline; :meth:`RoutePath.locate` projects a position onto it,
giving the arc length along the route (s) and the signed lateral offset (left of the path
positive in highway-env's frame, whose y axis points down on the screen). :func:`crossing`
finds where two paths cross at an angle (a crossing, not two paths that join and run on
together): the arc lengths of the intersection point along each; :func:`joining`, where one
path joins another and runs on along it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from highway_env.utils import are_polygons_intersecting  # the overlap test of highway-env's own collisions

from chmpc.core.game import FloatArray

#: Paths closer than this [m] at their nearest samples are tested for an exact crossing.
NEAR = 2.0
#: Two paths meeting at less than this angle [rad] join rather than cross.
MIN_CROSSING_ANGLE = np.radians(20.0)


@dataclass(frozen=True, eq=False)
class RoutePath:
    """A polyline ``points`` (m, 2) with the arc length ``arc`` (m,) at each point."""

    points: FloatArray
    arc: FloatArray

    @classmethod
    def from_lanes(cls, lanes: list, step: float = 0.5) -> RoutePath:  # noqa: ANN001 - highway-env lanes
        """The centre lines of ``lanes`` (in driving order) sampled every ``step`` m, joined."""
        pts = []
        for lane in lanes:
            n = max(2, int(np.ceil(lane.length / step)) + 1)
            pts.append(np.array([lane.position(s, 0.0) for s in np.linspace(0.0, lane.length, n)]))
        points = np.concatenate(pts)
        keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-9])
        points = points[keep]  # a lane's end is the next lane's start: no zero-length segment
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
        return cls(points, arc)

    @property
    def length(self) -> float:
        return float(self.arc[-1])

    def locate(self, position: FloatArray) -> tuple[float, float]:
        """(s, lateral): the arc length of the nearest point of the path to ``position`` and the
        signed distance to it (positive to the left of the direction of travel in
        highway-env's frame). Before the start or past the end, s extends the first or last
        segment."""
        p = np.asarray(position, dtype=np.float64)
        a, b = self.points[:-1], self.points[1:]
        d = b - a
        seg2 = np.einsum("ij,ij->i", d, d)
        t = np.einsum("ij,ij->i", p - a, d) / seg2
        t_in = np.clip(t, 0.0, 1.0)
        dist = np.linalg.norm(a + t_in[:, None] * d - p, axis=1)
        i = int(np.argmin(dist))
        ti = float(t[i]) if (i == 0 and t[i] < 0.0) or (i == len(d) - 1 and t[i] > 1.0) else float(t_in[i])
        seg = float(np.sqrt(seg2[i]))
        s = float(self.arc[i] + ti * seg)
        rel = p - a[i]
        lateral = float((d[i, 0] * rel[1] - d[i, 1] * rel[0]) / seg)
        return s, lateral

    def sample(self, step: float) -> tuple[FloatArray, FloatArray]:
        """(points, headings): the path at the arcs 0, step, 2 step, ... up to its length,
        interpolated between its samples, with the unit direction of travel there: (n, 2) each."""
        arcs = np.arange(0.0, self.length + 1e-9, step)
        points = np.column_stack([np.interp(arcs, self.arc, self.points[:, k]) for k in range(2)])
        i = np.clip(np.searchsorted(self.arc, arcs, side="right") - 1, 0, len(self.points) - 2)
        d = self.points[i + 1] - self.points[i]
        return points, d / np.linalg.norm(d, axis=1, keepdims=True)

    def heading_at(self, s: float) -> FloatArray:
        """The unit direction of travel at arc length ``s``."""
        i = int(np.clip(np.searchsorted(self.arc, s) - 1, 0, len(self.points) - 2))
        d = self.points[i + 1] - self.points[i]
        return d / np.linalg.norm(d)


def segment_intersection(p: FloatArray, p2: FloatArray, q: FloatArray, q2: FloatArray) -> tuple[float, float] | None:
    """(t, u) in [0, 1]^2 with p + t (p2 - p) = q + u (q2 - q), or None (parallel or apart)."""
    r, s = p2 - p, q2 - q
    den = r[0] * s[1] - r[1] * s[0]
    if abs(den) < 1e-12:
        return None
    qp = q - p
    t = (qp[0] * s[1] - qp[1] * s[0]) / den
    u = (qp[0] * r[1] - qp[1] * r[0]) / den
    return (t, u) if (0.0 <= t <= 1.0 and 0.0 <= u <= 1.0) else None


def crossing(first: RoutePath, second: RoutePath) -> tuple[float, float] | None:
    """(s_first, s_second): the arc lengths, along each path, of the first point (along
    ``first``) where the two cross at an angle of at least :data:`MIN_CROSSING_ANGLE`; None
    if they do not cross (apart, or joining at a shallow angle)."""
    a, b = first.points, second.points
    gap = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    near_i, near_j = np.nonzero(gap < NEAR)
    for i in sorted(set(near_i.tolist())):  # along the first path, in order
        for j in sorted(set(near_j[near_i == i].tolist())):
            for ii in (i - 1, i):
                for jj in (j - 1, j):
                    if not (0 <= ii < len(a) - 1 and 0 <= jj < len(b) - 1):
                        continue
                    hit = segment_intersection(a[ii], a[ii + 1], b[jj], b[jj + 1])
                    if hit is None:
                        continue
                    da, db = a[ii + 1] - a[ii], b[jj + 1] - b[jj]
                    cos = abs(float(da @ db)) / (np.linalg.norm(da) * np.linalg.norm(db))
                    if np.arccos(min(cos, 1.0)) < MIN_CROSSING_ANGLE:
                        continue
                    t, u = hit
                    return (float(first.arc[ii] + t * (first.arc[ii + 1] - first.arc[ii])),
                            float(second.arc[jj] + u * (second.arc[jj + 1] - second.arc[jj])))
    return None


#: Within this [m] of the other path, a path runs on it (a join, :func:`joining`).
ON_PATH = 0.25


def joining(first: RoutePath, second: RoutePath) -> tuple[float, float] | None:
    """(s_first, s_second): where ``second`` joins ``first`` and runs on along it to its end (a
    turn into the same exit lane): the arc lengths of the first of ``second``'s samples from
    which every later one lies within :data:`ON_PATH` of ``first``, heading its way; None if
    ``second`` starts on ``first`` (the same road, not a join) or never joins it."""
    located = [first.locate(p) for p in second.points]
    on = np.array([abs(lat) <= ON_PATH and 0.0 <= s <= first.length for s, lat in located])
    if not on[-1] or on.all():
        return None
    j = int(len(on) - np.argmin(on[::-1]))  # the first index of the last run of samples on the path
    if j >= len(second.points) - 1 or float(second.heading_at(second.arc[j]) @ first.heading_at(located[j][0])) <= 0.0:
        return None
    return located[j][0], float(second.arc[j])


def point_segment_distance(p: FloatArray, a: FloatArray, b: FloatArray) -> float:
    d = b - a
    t = float(np.clip((p - a) @ d / (d @ d), 0.0, 1.0))
    return float(np.linalg.norm(a + t * d - p))


def rectangles_gap(first: FloatArray, second: FloatArray) -> float:
    """The distance [m] between two convex polygons (corners in order, (4, 2) each, as
    highway-env's ``polygon()[:4]``): 0 if they overlap, else the least corner-to-edge distance."""
    pa, pb = np.vstack([first, first[:1]]), np.vstack([second, second[:1]])
    if are_polygons_intersecting(pa, pb, np.zeros(2), np.zeros(2))[0]:
        return 0.0
    best = np.inf
    for pts, poly in ((first, pb), (second, pa)):
        for p in pts:
            for k in range(4):
                best = min(best, point_segment_distance(p, poly[k], poly[k + 1]))
    return float(best)
