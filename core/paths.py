"""Shortest paths that keep a clearance from polygon obstacles.

The free space is the plane minus every polygon grown by a disc of radius `clearance_m` (a point
is free when it lies outside every polygon and at least clearance_m from every edge). Its
shortest paths are straight segments tangent to the circles of radius clearance_m round the
polygons' convex vertices, joined by arcs of those circles (the grown polygons' rounded
corners). `ClearancePlanner` builds that tangent graph once:

- nodes: the tangent points of every bitangent of two vertex circles (two outer, two inner), each
  with the sense (counter-clockwise or clockwise) in which a path passes round its circle there;
- segment edges: a bitangent is kept when it stays clearance_m from every polygon edge (within a
  relative `TOLERANCE`: its own two circles' vertices are exactly clearance_m away) and outside
  every polygon;
- arc edges: between neighbouring nodes of the same circle and sense, in that sense, when the
  arc stays on the vertex's rounded corner (between the outward normals of its two edges) and
  clear of the other polygons. Clearance along a circle is sampled every `ARC_CHECK_RAD` once,
  so an arc is checked by a lookup.

Dijkstra from the goal (scipy.sparse.csgraph) gives every node's distance to the goal; a query
from any point only adds that point's own tangents (`route_from`), so the simulated operator can
re-plan from wherever the robot is. A query point closer than clearance_m to an obstacle (the
robot inside l_safe) may leave with the clearance it has: its first segment needs only
min(clearance_m, its own clearance), as a person would back off an obstacle they are near.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import sparse
from scipy.sparse import csgraph

TOLERANCE = 1e-7
"""Relative slack of the clearance tests (a tangent point is exactly clearance_m from its
vertex; rounding must not reject it)."""
ARC_CHECK_RAD = math.radians(1.0)
_ARC_EPS_M = 1e-12  # csgraph drops explicit zeros: coincident nodes are joined by this length
_TWO_PI = 2.0 * math.pi
_CCW, _CW = 1, -1


@dataclass(frozen=True, slots=True)
class Route:
    """A path from a point to the goal: length_m, and its vertices (n, 2) in metres with the arcs
    drawn as chords of at most `ARC_CHECK_RAD` each (for figures; length_m is exact)."""

    length_m: float
    points_m: NDArray[np.float64]

    @property
    def first_direction(self) -> tuple[float, float]:
        """Unit vector of the first non-degenerate leg; (0, 0) for a path of one point."""
        start = self.points_m[0]
        for q in self.points_m[1:]:
            d = q - start
            n = math.hypot(float(d[0]), float(d[1]))
            if n > 1e-9:
                return float(d[0]) / n, float(d[1]) / n
        return 0.0, 0.0


def _edges_of(polygons: Sequence[NDArray[np.float64]]) -> NDArray[np.float64]:
    """(m, 4) x1, y1, x2, y2 of every polygon edge."""
    if not polygons:
        return np.zeros((0, 4))
    return np.vstack([np.hstack([p, np.roll(p, -1, axis=0)]) for p in polygons])


def _point_segments_distance(
    p: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Distances from points p (..., 2) to segments a-b (..., 2), broadcast."""
    d = b - a
    den = np.maximum(np.einsum("...i,...i->...", d, d), 1e-300)
    t = np.clip(np.einsum("...i,...i->...", p - a, d) / den, 0.0, 1.0)
    q = a + t[..., None] * d
    return np.asarray(np.hypot(p[..., 0] - q[..., 0], p[..., 1] - q[..., 1]))


def _cross(
    o: NDArray[np.float64], u: NDArray[np.float64], v: NDArray[np.float64]
) -> NDArray[np.float64]:
    return np.asarray(
        (u[..., 0] - o[..., 0]) * (v[..., 1] - o[..., 1])
        - (u[..., 1] - o[..., 1]) * (v[..., 0] - o[..., 0])
    )


def segment_clearance_m(
    p: NDArray[np.float64], q: NDArray[np.float64], edges_m: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(n,) smallest distance from each segment p[i]-q[i] ((n, 2) each) to the edges (m, 4);
    0 where a segment crosses an edge; +inf without edges."""
    n = p.shape[0]
    out = np.full(n, math.inf)
    if edges_m.shape[0] == 0 or n == 0:
        return out
    a_all, b_all = edges_m[:, :2], edges_m[:, 2:]
    chunk = max(1, 200_000 // edges_m.shape[0])
    for lo in range(0, n, chunk):
        pp = p[lo : lo + chunk, None, :]
        qq = q[lo : lo + chunk, None, :]
        a, b = a_all[None, :, :], b_all[None, :, :]
        d = np.minimum(
            np.minimum(_point_segments_distance(pp, a, b), _point_segments_distance(qq, a, b)),
            np.minimum(_point_segments_distance(a, pp, qq), _point_segments_distance(b, pp, qq)),
        )
        d1, d2 = _cross(a, b, pp), _cross(a, b, qq)
        d3, d4 = _cross(pp, qq, a), _cross(pp, qq, b)
        crossing = (d1 * d2 < 0.0) & (d3 * d4 < 0.0)
        out[lo : lo + chunk] = np.where(crossing, 0.0, d).min(axis=1)
    return out


def points_inside(
    points_m: NDArray[np.float64], polygons: Sequence[NDArray[np.float64]]
) -> NDArray[np.bool_]:
    """(n,) True where a point (n, 2) lies inside any polygon (even-odd rule per polygon)."""
    n = points_m.shape[0]
    if not polygons or n == 0:
        return np.zeros(n, dtype=bool)
    edges = _edges_of(polygons)
    offsets = np.cumsum([0] + [p.shape[0] for p in polygons[:-1]])
    x1, y1, x2, y2 = edges[:, 0], edges[:, 1], edges[:, 2], edges[:, 3]
    out = np.zeros(n, dtype=bool)
    chunk = max(1, 200_000 // edges.shape[0])
    for lo in range(0, n, chunk):
        px = points_m[lo : lo + chunk, 0:1]
        py = points_m[lo : lo + chunk, 1:2]
        straddles = (y1 > py) != (y2 > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = x1 + (py - y1) * (x2 - x1) / (y2 - y1)
        crossings = (straddles & (px < x_cross)).astype(np.int64)
        per_polygon = np.add.reduceat(crossings, offsets, axis=1)
        out[lo : lo + chunk] = np.any(per_polygon % 2 == 1, axis=1)
    return out


def clearance_at(point_xy_m: ArrayLike, polygons: Sequence[NDArray[np.float64]]) -> float:
    """Distance from the point to the nearest polygon edge; 0 inside a polygon; inf without."""
    p = np.asarray(point_xy_m, dtype=np.float64).reshape(1, 2)
    if not polygons:
        return math.inf
    if points_inside(p, polygons)[0]:
        return 0.0
    edges = _edges_of(polygons)
    return float(_point_segments_distance(p, edges[:, :2], edges[:, 2:]).min())


@dataclass(frozen=True, slots=True)
class _Circles:
    """The convex vertices: centres (c, 2), the rounded corner's start angle a_in (c,) and its
    counter-clockwise span (c,), and per circle the clearance samples every ARC_CHECK_RAD over
    the span (free (c, s) with s the longest sample count; padded False)."""

    centres: NDArray[np.float64]
    a_in: NDArray[np.float64]
    span: NDArray[np.float64]
    free_prefix: NDArray[np.int64]  # (c, s + 1) cumulative count of blocked samples
    n_samples: NDArray[np.int64]


def _convex_vertices(
    polygons: Sequence[NDArray[np.float64]],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.intp]]:
    """Centres (c, 2), a_in (c,), span (c,) and owning polygon (c,) of the convex vertices."""
    centres, a_in, span, owner = [], [], [], []
    for index, poly in enumerate(polygons):
        area2 = float(np.dot(poly[:, 0], np.roll(poly[:, 1], -1)))
        area2 -= float(np.dot(np.roll(poly[:, 0], -1), poly[:, 1]))
        ring = poly if area2 > 0.0 else poly[::-1]  # counter-clockwise
        prev, nxt = np.roll(ring, 1, axis=0), np.roll(ring, -1, axis=0)
        d_in, d_out = ring - prev, nxt - ring
        turn = d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0]
        for k in np.flatnonzero(turn > 0.0):
            # outward normal of an edge with direction d on a CCW ring: (d_y, -d_x)
            n_in = math.atan2(-float(d_in[k, 0]), float(d_in[k, 1]))
            n_out = math.atan2(-float(d_out[k, 0]), float(d_out[k, 1]))
            centres.append(ring[k])
            a_in.append(n_in)
            span.append((n_out - n_in) % _TWO_PI)
            owner.append(index)
    if not centres:
        return np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.intp)
    return (
        np.array(centres, dtype=np.float64),
        np.array(a_in),
        np.array(span),
        np.array(owner, dtype=np.intp),
    )


class ClearancePlanner:
    """The tangent graph of a static world for one clearance and one goal (module docstring).

    polygons: each (k, 2) float64 vertices in metres (simple, either winding, may be concave or
    overlap); clearance_m > 0; goal_xy_m: (2,). `route_from(point)` is the shortest route to the
    goal, None when there is none.
    """

    def __init__(
        self,
        polygons: Sequence[ArrayLike],
        *,
        clearance_m: float,
        goal_xy_m: ArrayLike,
    ) -> None:
        if not (math.isfinite(clearance_m) and clearance_m > 0.0):
            raise ValueError(f"clearance_m: expected a finite number > 0, got {clearance_m!r}")
        self.polygons = [np.asarray(p, dtype=np.float64) for p in polygons]
        self.clearance_m = float(clearance_m)
        self.goal = np.asarray(goal_xy_m, dtype=np.float64).reshape(2)
        self.edges = _edges_of(self.polygons)
        self._need = self.clearance_m * (1.0 - TOLERANCE)
        self._circles = self._build_circles()
        self._build_graph()

    # -- construction ---------------------------------------------------------------------

    def _build_circles(self) -> _Circles:
        """The vertex circles and the clearance of their rounded corners, sampled. A sample
        closer than clearance_m to an edge is within 2 clearance_m of the circle's centre, so only
        those edges are tested; a sample clear of every edge can only be inside a polygon that
        contains the centre, so only those polygons are."""
        r = self.clearance_m
        centres, a_in, span, owner = _convex_vertices(self.polygons)
        c = centres.shape[0]
        if c == 0:
            empty = np.zeros(0, dtype=np.int64)
            return _Circles(centres, a_in, span, np.zeros((0, 2), dtype=np.int64), empty)
        counts = np.ceil(span / ARC_CHECK_RAD).astype(np.int64) + 1
        width = int(counts.max())
        # (c, width) sample angles; the samples past a circle's own count are padding
        steps = np.where(counts > 1, span / np.maximum(counts - 1, 1), 0.0)[:, None]
        index = np.arange(width)[None, :]
        angles = a_in[:, None] + np.minimum(index * steps, span[:, None])
        pts = centres[:, None, :] + r * np.stack((np.cos(angles), np.sin(angles)), axis=-1)
        blocked = np.zeros((c, width), dtype=bool)
        e = self.edges
        near = _point_segments_distance(centres[:, None, :], e[None, :, :2], e[None, :, 2:])
        pc, pe = np.nonzero(near < 2.0 * r)
        if pc.size:
            d = _point_segments_distance(pts[pc], e[pe, None, :2], e[pe, None, 2:])
            np.logical_or.at(blocked, pc, d < self._need)
        for k, poly in enumerate(self.polygons):
            holds = np.flatnonzero(
                (owner != k) & points_inside(centres, [poly]) & ~blocked.all(axis=1)
            )
            for i in holds:
                blocked[i] |= points_inside(pts[i], [poly])
        blocked &= index < counts[:, None]
        prefix = np.zeros((c, width + 1), dtype=np.int64)
        prefix[:, 1:] = np.cumsum(blocked, axis=1)
        return _Circles(centres, a_in, span, prefix, counts)

    def _point_clearance(self, pts: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n,) distance from each point (n, 2) to the nearest edge."""
        out = np.full(pts.shape[0], math.inf)
        e = self.edges
        if e.shape[0] == 0:
            return out
        chunk = max(1, 200_000 // e.shape[0])
        for lo in range(0, pts.shape[0], chunk):
            p = pts[lo : lo + chunk, None, :]
            out[lo : lo + chunk] = _point_segments_distance(p, e[None, :, :2], e[None, :, 2:]).min(
                axis=1
            )
        return out

    def _bitangents(
        self,
    ) -> tuple[
        NDArray[np.intp],
        NDArray[np.intp],
        NDArray[np.float64],
        NDArray[np.float64],
        NDArray[np.float64],
        NDArray[np.float64],
    ]:
        """Every bitangent of two vertex circles: circle ids i, j (k,), tangent points ti, tj
        (k, 2), the sense of travel i -> j at ti and tj (k,)."""
        cc = self._circles.centres
        r = self.clearance_m
        c = cc.shape[0]
        if c < 2:
            z, zi = np.zeros(0), np.zeros(0, dtype=np.intp)
            return zi, zi, np.zeros((0, 2)), np.zeros((0, 2)), z, z
        i, j = np.triu_indices(c, k=1)
        w = cc[j] - cc[i]
        dist = np.hypot(w[:, 0], w[:, 1])
        ok = dist > 1e-12
        i, j, w, dist = i[ok], j[ok], w[ok], dist[ok]
        u = w / dist[:, None]
        left = np.column_stack((-u[:, 1], u[:, 0]))
        parts = []
        for sign in (1.0, -1.0):  # outer tangents: the same offset on both circles
            off = sign * r * left
            parts.append((i, j, cc[i] + off, cc[j] + off))
        inner = dist > 2.0 * r
        ii, jj, ui, di = i[inner], j[inner], u[inner], dist[inner]
        beta = np.arccos(2.0 * r / di)
        base = np.arctan2(ui[:, 1], ui[:, 0])
        for sign in (1.0, -1.0):  # inner tangents: point-symmetric about the midpoint
            ang = base + sign * beta
            ti = cc[ii] + r * np.column_stack((np.cos(ang), np.sin(ang)))
            mid = 0.5 * (cc[ii] + cc[jj])
            parts.append((ii, jj, ti, 2.0 * mid - ti))
        ci = np.concatenate([p[0] for p in parts]).astype(np.intp)
        cj = np.concatenate([p[1] for p in parts]).astype(np.intp)
        ti = np.vstack([p[2] for p in parts])
        tj = np.vstack([p[3] for p in parts])
        travel = tj - ti
        si = np.sign(_cross(cc[ci], ti, ti + travel))
        sj = np.sign(_cross(cc[cj], tj, tj + travel))
        return ci, cj, ti, tj, si, sj

    def _point_tangents(
        self, p: NDArray[np.float64]
    ) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]:
        """Tangents from point p to every circle it lies outside of: circle ids (k,), tangent
        points (k, 2), the sense at the tangent point of travel p -> tangent point (k,)."""
        cc = self._circles.centres
        r = self.clearance_m
        w = p - cc
        dist = np.hypot(w[:, 0], w[:, 1])
        ok = np.flatnonzero(dist > r * (1.0 + 1e-9))
        if ok.size == 0:
            return ok, np.zeros((0, 2)), np.zeros(0)
        gamma = np.arccos(r / dist[ok])
        base = np.arctan2(w[ok, 1], w[ok, 0])
        ids = np.concatenate([ok, ok])
        ang = np.concatenate([base + gamma, base - gamma])
        t = cc[ids] + r * np.column_stack((np.cos(ang), np.sin(ang)))
        sense = np.sign(_cross(cc[ids], t, t + (t - p)))
        return ids, t, sense

    def _angle_key(self, circle: NDArray[np.intp], pts: NDArray[np.float64]) -> NDArray[np.float64]:
        """(θ - a_in) mod 2π of points on their circles: the position along the rounded corner."""
        cc = self._circles.centres[circle]
        theta = np.arctan2(pts[:, 1] - cc[:, 1], pts[:, 0] - cc[:, 0])
        return np.asarray((theta - self._circles.a_in[circle]) % _TWO_PI)

    def _on_corner(self, circle: NDArray[np.intp], key: NDArray[np.float64]) -> NDArray[np.bool_]:
        span = self._circles.span[circle]
        slack = 1e-6
        return np.asarray((key <= span + slack) | (key >= _TWO_PI - slack))

    def _arc_free(self, circle: int, key_a: float, key_b: float) -> bool:
        """The rounded corner of `circle` is clear between positions key_a <= key_b (its
        samples in between; the ends are tangent points, checked with their segments)."""
        circles = self._circles
        n = int(circles.n_samples[circle])
        if n <= 1:
            return True
        step = float(circles.span[circle]) / (n - 1)
        lo = math.ceil(key_a / step - 1e-9)
        hi = min(n - 1, math.floor(key_b / step + 1e-9))
        if hi < lo:
            return True
        return bool(circles.free_prefix[circle, hi + 1] == circles.free_prefix[circle, lo])

    def _corner_points(self, circle: int, keys: NDArray[np.float64]) -> NDArray[np.float64]:
        ang = self._circles.a_in[circle] + keys
        c = self._circles.centres[circle]
        return np.asarray(c + self.clearance_m * np.column_stack((np.cos(ang), np.sin(ang))))

    def _build_graph(self) -> None:
        ci, cj, ti, tj, si, sj = self._bitangents()
        # a tangent point off its rounded corner is closer than clearance_m to the corner's own
        # edges: drop those first (cheap), then test the rest against every edge
        keep = self._on_corner(ci, self._angle_key(ci, ti)) & self._on_corner(
            cj, self._angle_key(cj, tj)
        )
        ci, cj, ti, tj, si, sj = ci[keep], cj[keep], ti[keep], tj[keep], si[keep], sj[keep]
        clear = segment_clearance_m(ti, tj, self.edges) >= self._need
        ci, cj, ti, tj, si, sj = ci[clear], cj[clear], ti[clear], tj[clear], si[clear], sj[clear]
        # goal tangents: travel tangent point -> goal is the reverse of goal -> tangent point
        gid, gt, gs = self._point_tangents(self.goal)
        g_gap = segment_clearance_m(gt, np.repeat(self.goal[None], gt.shape[0], 0), self.edges)
        gkeep = g_gap >= min(self._need, clearance_at(self.goal, self.polygons) * (1 - TOLERANCE))
        gid, gt, gs = gid[gkeep], gt[gkeep], -gs[gkeep]
        # nodes: 0 is the goal; then per kept bitangent (ti, si), (tj, sj), (tj, -sj), (ti, -si)
        k = ci.shape[0]
        circle = np.concatenate([ci, cj, cj, ci, gid]).astype(np.intp)
        xy = np.vstack([ti, tj, tj, ti, gt]) if k + gid.size else np.zeros((0, 2))
        sense = np.concatenate([si, sj, -sj, -si, gs]).astype(np.int64)
        inside = points_inside(xy, self.polygons) if xy.shape[0] else np.zeros(0, bool)
        key = self._angle_key(circle, xy) if xy.shape[0] else np.zeros(0)
        valid = ~inside & self._on_corner(circle, key) if xy.shape[0] else np.zeros(0, bool)
        n = 1 + xy.shape[0]
        self._node_xy = np.vstack([self.goal[None], xy])
        self._node_circle = np.concatenate([[-1], circle]).astype(np.intp)
        self._node_sense = np.concatenate([[0], sense])
        self._node_key = np.concatenate([[0.0], key])
        rows: list[NDArray[np.intp]] = []
        cols: list[NDArray[np.intp]] = []
        lens: list[NDArray[np.float64]] = []
        # segment edges (directed: travel from the first node of each pair to the second)
        idx = np.arange(k)
        a1, b1 = 1 + idx, 1 + k + idx  # (ti, si) -> (tj, sj)
        a2, b2 = 1 + 2 * k + idx, 1 + 3 * k + idx  # (tj, -sj) -> (ti, -si)
        seg_len = np.hypot(*(tj - ti).T) if k else np.zeros(0)
        ok = valid[a1 - 1] & valid[b1 - 1]
        rows += [a1[ok], a2[ok]]
        cols += [b1[ok], b2[ok]]
        lens += [seg_len[ok] + _ARC_EPS_M, seg_len[ok] + _ARC_EPS_M]
        g_nodes = 1 + 4 * k + np.arange(gid.size)
        g_ok = valid[g_nodes - 1]
        rows.append(g_nodes[g_ok])
        cols.append(np.zeros(int(g_ok.sum()), dtype=np.intp))
        lens.append(np.hypot(*(gt[g_ok] - self.goal).T) + _ARC_EPS_M)
        # arc edges: neighbours along each circle in its sense
        self._by_circle: dict[tuple[int, int], tuple[NDArray[np.float64], NDArray[np.intp]]] = {}
        node_ids = np.arange(1, n)
        for c in range(self._circles.centres.shape[0]):
            for s in (_CCW, _CW):
                sel = node_ids[(circle == c) & (sense == s) & valid]
                if sel.size == 0:
                    continue
                keys = np.array(
                    [_clip_key(float(v), float(self._circles.span[c])) for v in key[sel - 1]]
                )
                order = np.argsort(keys, kind="stable")
                sel, keys = sel[order], keys[order]
                self._by_circle[(c, s)] = (keys, sel)
                for a, b in zip(range(sel.size - 1), range(1, sel.size), strict=True):
                    if not self._arc_free(c, float(keys[a]), float(keys[b])):
                        continue
                    length = self.clearance_m * float(keys[b] - keys[a]) + _ARC_EPS_M
                    src, dst = (sel[a], sel[b]) if s == _CCW else (sel[b], sel[a])
                    rows.append(np.array([src]))
                    cols.append(np.array([dst]))
                    lens.append(np.array([length]))
        r_all = np.concatenate(rows) if rows else np.zeros(0, np.intp)
        c_all = np.concatenate(cols) if cols else np.zeros(0, np.intp)
        l_all = np.concatenate(lens) if lens else np.zeros(0)
        graph = sparse.csr_matrix((l_all, (r_all, c_all)), shape=(n, n))
        # distances to the goal: Dijkstra from node 0 on the reversed graph
        dist, pred = csgraph.dijkstra(graph.T.tocsr(), indices=0, return_predecessors=True)
        self._dist = np.asarray(dist)
        self._pred = np.asarray(pred)  # toward the goal: the next node on the way
        self.n_nodes = n
        self.n_segments = int(ok.sum())

    # -- queries --------------------------------------------------------------------------

    def route_from(self, point_xy_m: ArrayLike) -> Route | None:
        """The shortest route from the point to the goal (None: unreachable, or the point is
        inside an obstacle). The first segment keeps min(clearance_m, the point's clearance)."""
        p = np.asarray(point_xy_m, dtype=np.float64).reshape(2)
        own = clearance_at(p, self.polygons)
        if own <= 0.0:
            return None
        need = min(self._need, own * (1.0 - TOLERANCE))
        best_len, best_first, best_node = math.inf, p, -1
        direct = segment_clearance_m(p[None], self.goal[None], self.edges)[0]
        if direct >= min(need, clearance_at(self.goal, self.polygons) * (1 - TOLERANCE)):
            best_len, best_first, best_node = float(np.hypot(*(self.goal - p))), self.goal, 0
        ids, t, sense = self._point_tangents(p)
        if ids.size:
            seg_ok = segment_clearance_m(np.repeat(p[None], ids.size, 0), t, self.edges) >= need
            keys = self._angle_key(ids, t)
            seg_ok &= self._on_corner(ids, keys)
            seg_ok &= ~points_inside(t, self.polygons)
            for m in np.flatnonzero(seg_ok):
                c, s = int(ids[m]), int(sense[m])
                entry = self._by_circle.get((c, s))
                if entry is None:
                    continue
                span = float(self._circles.span[c])
                key = _clip_key(float(keys[m]), span)
                arc_keys, arc_nodes = entry
                if s == _CCW:
                    pos = int(np.searchsorted(arc_keys, key - 1e-12, side="left"))
                    if pos >= arc_keys.size:
                        continue
                    ka, kb = key, float(arc_keys[pos])
                else:
                    pos = int(np.searchsorted(arc_keys, key + 1e-12, side="right")) - 1
                    if pos < 0:
                        continue
                    ka, kb = float(arc_keys[pos]), key
                node = int(arc_nodes[pos])
                rest = float(self._dist[node])
                if not math.isfinite(rest):
                    continue
                first = float(np.hypot(*(t[m] - p)))
                total = first + self.clearance_m * max(0.0, kb - ka) + rest
                if total < best_len and self._arc_free(c, ka, kb):
                    best_len, best_first, best_node = total, t[m], node
        if best_node < 0:
            # Inside the clearance of a corner there may be no tangent that keeps what clearance
            # the point has: go straight to the nearest-by-route node instead (an upper bound,
            # exact whenever the shortest way starts with a tangent).
            best_node, best_len = self._straight_to_node(p, need)
            if best_node < 0:
                return None
            best_first = self._node_xy[best_node]
        return Route(best_len, self._polyline(p, best_first, best_node))

    def _straight_to_node(self, p: NDArray[np.float64], need: float) -> tuple[int, float]:
        """The node (>= 1) that a straight segment from p reaches with `need` clearance and that
        is closest to the goal by that segment and its route: (node, length), (-1, inf)."""
        finite = np.flatnonzero(np.isfinite(self._dist[1:])) + 1
        if finite.size == 0:
            return -1, math.inf
        ends = self._node_xy[finite]
        gaps = segment_clearance_m(np.repeat(p[None], finite.size, 0), ends, self.edges)
        total = np.hypot(ends[:, 0] - p[0], ends[:, 1] - p[1]) + self._dist[finite]
        total[gaps < need] = math.inf
        k = int(np.argmin(total))
        if not math.isfinite(total[k]):
            return -1, math.inf
        return int(finite[k]), float(total[k])

    def _polyline(
        self, p: NDArray[np.float64], first: NDArray[np.float64], node: int
    ) -> NDArray[np.float64]:
        """The route's vertices: p, its tangent point `first`, then the graph's nodes from
        `node` to the goal, arcs drawn as chords."""
        pts = [p]
        if node == 0:
            pts.append(self.goal)
            return np.array(pts, dtype=np.float64)
        pts.append(first)
        pts += self._arc_points(first, self._node_xy[node], int(self._node_circle[node]))
        while node != 0:
            nxt = int(self._pred[node])
            if nxt == 0:
                pts.append(self.goal)
                break
            same = self._node_circle[nxt] == self._node_circle[node]
            circle = int(self._node_circle[node]) if same else -1
            pts += self._arc_points(self._node_xy[node], self._node_xy[nxt], circle)
            node = nxt
        return np.array(pts, dtype=np.float64)

    def _arc_points(
        self, a: NDArray[np.float64], b: NDArray[np.float64], circle: int
    ) -> list[NDArray[np.float64]]:
        """Points from a to b: along the circle when both lie on it, else the chord b."""
        if circle < 0:
            return [b]
        c = self._circles.centres[circle]
        r = self.clearance_m
        ta = math.atan2(a[1] - c[1], a[0] - c[0])
        tb = math.atan2(b[1] - c[1], b[0] - c[0])
        sweep = math.remainder(tb - ta, _TWO_PI)
        n = max(1, math.ceil(abs(sweep) / ARC_CHECK_RAD))
        ang = ta + sweep * np.arange(1, n + 1) / n
        return list(c + r * np.column_stack((np.cos(ang), np.sin(ang))))

    def distance_m(self, point_xy_m: ArrayLike) -> float:
        """Length of the shortest route from the point to the goal (inf when there is none)."""
        route = self.route_from(point_xy_m)
        return math.inf if route is None else route.length_m


def _clip_key(key: float, span: float) -> float:
    """A corner position in [0, span] (keys just below 2π are the corner's start)."""
    if key > span:
        return 0.0 if key > 0.5 * (span + _TWO_PI) else span
    return key


def shortest_path(
    start_xy_m: ArrayLike,
    goal_xy_m: ArrayLike,
    polygons: Sequence[ArrayLike],
    *,
    clearance_m: float,
) -> Route | None:
    """The shortest path from start to goal keeping clearance_m from every polygon, or None."""
    planner = ClearancePlanner(polygons, clearance_m=clearance_m, goal_xy_m=goal_xy_m)
    return planner.route_from(start_xy_m)


# ---------------------------------------------------------------- the operator's field

# 16 neighbours, the 8 of the grid and the 8 knight moves, as the 8 undirected offsets
_OFFSETS = ((1, 0), (0, 1), (1, 1), (1, -1), (2, 1), (1, 2), (2, -1), (1, -2))


class GoalField:
    """Distance to the goal over a grid, for choosing a direction from anywhere quickly.

    Cells are squares of cell_m over bounds_m (x_min, y_min, x_max, y_max). A cell whose centre
    is inside a polygon or closer than min_clearance_m to one is blocked; between min_clearance_m
    and clearance_m the cost of crossing it rises quadratically to 1 + penalty (a person keeps
    away from obstacles but may pass closer where it must); beyond clearance_m it is 1. The
    value is the cheapest cost-weighted path over the 16-neighbour grid (the 8 neighbours and
    the knight moves, so distances are within 2.8 % of Euclidean in free space), by
    Dijkstra from the goal's cell. `value(x, y)` interpolates bilinearly over the finite corners
    (inf where all four are blocked or outside the bounds); `clearance(x, y)` is the nearest
    cell centre's distance to the obstacles (inf beyond clearance_m + cell_m).
    """

    def __init__(
        self,
        polygons: Sequence[ArrayLike],
        *,
        goal_xy_m: ArrayLike,
        bounds_m: tuple[float, float, float, float],
        cell_m: float = 0.1,
        clearance_m: float,
        min_clearance_m: float,
        penalty: float = 4.0,
    ) -> None:
        x0, y0, x1, y1 = (float(v) for v in bounds_m)
        if not (x1 > x0 and y1 > y0 and cell_m > 0.0):
            raise ValueError(f"GoalField: bad bounds {bounds_m!r} or cell_m {cell_m!r}")
        if not 0.0 <= min_clearance_m <= clearance_m:
            raise ValueError(
                f"GoalField: expected 0 <= min_clearance_m <= clearance_m, got "
                f"{min_clearance_m!r}, {clearance_m!r}"
            )
        self.polygons = [np.asarray(p, dtype=np.float64) for p in polygons]
        self.cell_m = float(cell_m)
        self.origin = (x0, y0)
        nx = math.ceil((x1 - x0) / cell_m)
        ny = math.ceil((y1 - y0) / cell_m)
        self.shape = (nx, ny)
        xs = np.asarray(x0 + (np.arange(nx) + 0.5) * cell_m, dtype=np.float64)
        ys = np.asarray(y0 + (np.arange(ny) + 0.5) * cell_m, dtype=np.float64)
        clear = self._cell_clearance(xs, ys, reach_m=clearance_m + cell_m)
        self._clearance = clear
        blocked = clear < min_clearance_m
        span = max(clearance_m - min_clearance_m, 1e-9)
        excess = np.clip((clearance_m - clear) / span, 0.0, 1.0)
        cost = 1.0 + penalty * excess**2
        self._values = self._solve(blocked, cost, np.asarray(goal_xy_m, dtype=np.float64))

    def _cell_clearance(
        self, xs: NDArray[np.float64], ys: NDArray[np.float64], *, reach_m: float
    ) -> NDArray[np.float64]:
        """(nx, ny) distance of each cell centre to the nearest edge, 0 inside a polygon; only
        resolved up to reach_m (inf beyond)."""
        nx, ny = xs.size, ys.size
        clear = np.full((nx, ny), math.inf)
        c = self.cell_m
        x0, y0 = self.origin
        for poly in self.polygons:
            lo = poly.min(axis=0) - reach_m
            hi = poly.max(axis=0) + reach_m
            i0, i1 = max(0, int((lo[0] - x0) / c)), min(nx, math.ceil((hi[0] - x0) / c))
            j0, j1 = max(0, int((lo[1] - y0) / c)), min(ny, math.ceil((hi[1] - y0) / c))
            if i1 <= i0 or j1 <= j0:
                continue
            gx, gy = np.meshgrid(xs[i0:i1], ys[j0:j1], indexing="ij")
            pts = np.column_stack((gx.ravel(), gy.ravel()))
            edges = _edges_of([poly])
            d = np.full(pts.shape[0], math.inf)
            for e in edges:
                d = np.minimum(d, _point_segments_distance(pts, e[:2], e[2:]))
            d[points_inside(pts, [poly])] = 0.0
            patch = clear[i0:i1, j0:j1]
            np.minimum(patch, d.reshape(patch.shape), out=patch)
        return clear

    def _solve(
        self, blocked: NDArray[np.bool_], cost: NDArray[np.float64], goal: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        nx, ny = self.shape
        n = nx * ny
        ids = np.arange(n).reshape(nx, ny)
        rows, cols, weights = [], [], []
        for dx, dy in _OFFSETS:
            a = ids[max(0, -dx) : nx - max(0, dx), max(0, -dy) : ny - max(0, dy)]
            b = ids[max(0, dx) : nx - max(0, -dx), max(0, dy) : ny - max(0, -dy)]
            ok = ~blocked.ravel()[a] & ~blocked.ravel()[b]
            if abs(dx) == 2 or abs(dy) == 2:  # a knight move also crosses two side cells
                sx, sy = (dx // 2, dy) if abs(dx) == 2 else (dx, dy // 2)
                for mx, my in ((sx, sy), (dx - sx, dy - sy)):
                    m = ids[max(0, -dx) : nx - max(0, dx), max(0, -dy) : ny - max(0, dy)]
                    mid = (m // ny + mx) * ny + (m % ny + my)
                    ok &= ~blocked.ravel()[mid]
            length = self.cell_m * math.hypot(dx, dy)
            w = length * 0.5 * (cost.ravel()[a] + cost.ravel()[b])
            rows.append(a[ok])
            cols.append(b[ok])
            weights.append(w[ok])
        graph = sparse.csr_matrix(
            (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
        )
        gi, gj = self._cell_of(float(goal[0]), float(goal[1]))
        values = np.full(n, math.inf)
        if 0 <= gi < nx and 0 <= gj < ny and not blocked[gi, gj]:
            start = int(ids[gi, gj])
            values = np.asarray(csgraph.dijkstra(graph, indices=start, directed=False))
            # from the goal point itself to its cell's centre
            cx = self.origin[0] + (gi + 0.5) * self.cell_m
            cy = self.origin[1] + (gj + 0.5) * self.cell_m
            values = values + math.hypot(float(goal[0]) - cx, float(goal[1]) - cy)
        return values.reshape(nx, ny)

    def _cell_of(self, x_m: float, y_m: float) -> tuple[int, int]:
        return (
            math.floor((x_m - self.origin[0]) / self.cell_m),
            math.floor((y_m - self.origin[1]) / self.cell_m),
        )

    def value(self, x_m: float, y_m: float) -> float:
        """Interpolated distance to the goal at the point; inf where it cannot be reached."""
        fx = (x_m - self.origin[0]) / self.cell_m - 0.5
        fy = (y_m - self.origin[1]) / self.cell_m - 0.5
        i, j = math.floor(fx), math.floor(fy)
        tx, ty = fx - i, fy - j
        nx, ny = self.shape
        total = weight = 0.0
        for di, dj, w in (
            (0, 0, (1 - tx) * (1 - ty)),
            (1, 0, tx * (1 - ty)),
            (0, 1, (1 - tx) * ty),
            (1, 1, tx * ty),
        ):
            a, b = i + di, j + dj
            if 0 <= a < nx and 0 <= b < ny:
                v = float(self._values[a, b])
                if math.isfinite(v):
                    total += w * v
                    weight += w
        return total / weight if weight > 1e-12 else math.inf

    def clearance(self, x_m: float, y_m: float) -> float:
        """Distance from the nearest cell centre to the obstacles (inf beyond the resolved reach
        or outside the bounds)."""
        i, j = self._cell_of(x_m, y_m)
        nx, ny = self.shape
        if 0 <= i < nx and 0 <= j < ny:
            return float(self._clearance[i, j])
        return math.inf
