"""The test oracle for path quality: the shortest path that keeps l_safe from every obstacle.

A visibility graph over the obstacles grown by l_safe, written for the tests and independent of
the planner: every polygon vertex carries `ARC_POINTS` nodes on the circle of radius l_safe
around it (the rounded corners of the grown polygon); an edge joins two nodes when the segment
between them stays at least l_safe cos(pi / ARC_POINTS) from every polygon edge (the chord
between two neighbouring arc nodes dips that far inside the circle). Dijkstra on that graph.

The chords make the oracle's path slightly shorter than the true shortest path (by well under
1 % here), so a ratio robot / oracle errs on the strict side. A path may start or end closer
than l_safe (the robot enters pattern 1 just inside it): segments from such an end point need
only keep the clearance the end point itself has.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

ARC_POINTS = 32


def _segment_distances(
    p: NDArray[np.float64], q: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(n, m) distances between segments p[i]q[i] (n, 2) and a[j]b[j] (m, 2)."""
    p, q = p[:, None, :], q[:, None, :]
    a, b = a[None, :, :], b[None, :, :]

    def point_seg(x: NDArray[np.float64], s0: NDArray[np.float64], s1: NDArray[np.float64]):
        d = s1 - s0
        den = np.maximum((d * d).sum(-1), 1e-18)
        t = np.clip(((x - s0) * d).sum(-1) / den, 0.0, 1.0)
        return np.linalg.norm(x - (s0 + t[..., None] * d), axis=-1)

    def cross(o: NDArray[np.float64], u: NDArray[np.float64], v: NDArray[np.float64]):
        return (u[..., 0] - o[..., 0]) * (v[..., 1] - o[..., 1]) - (u[..., 1] - o[..., 1]) * (
            v[..., 0] - o[..., 0]
        )

    d1, d2 = cross(a, b, p), cross(a, b, q)
    d3, d4 = cross(p, q, a), cross(p, q, b)
    crossing = (d1 * d2 < 0.0) & (d3 * d4 < 0.0)
    dist = np.minimum(
        np.minimum(point_seg(p, a, b), point_seg(q, a, b)),
        np.minimum(point_seg(a, p, q), point_seg(b, p, q)),
    )
    return np.where(crossing, 0.0, dist)


def _edges(polygons: Sequence[NDArray[np.float64]]) -> tuple[NDArray[np.float64], ...]:
    a = np.concatenate([poly for poly in polygons])
    b = np.concatenate([np.roll(poly, -1, axis=0) for poly in polygons])
    return a, b


def _inside_any(point: NDArray[np.float64], polygons: Sequence[NDArray[np.float64]]) -> bool:
    x, y = point
    for poly in polygons:
        inside = False
        for (x0, y0), (x1, y1) in zip(poly, np.roll(poly, -1, axis=0), strict=True):
            if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
                inside = not inside
        if inside:
            return True
    return False


def clearance_m(point_xy_m: Sequence[float], polygons: Sequence[NDArray[np.float64]]) -> float:
    """Distance from the point to the nearest polygon edge (0 inside a polygon)."""
    p = np.asarray(point_xy_m, dtype=np.float64)
    if _inside_any(p, polygons):
        return 0.0
    a, b = _edges(polygons)
    return float(_segment_distances(p[None, :], p[None, :], a, b).min())


def shortest_path_m(
    start_xy_m: Sequence[float],
    goal_xy_m: Sequence[float],
    polygons: Sequence[NDArray[np.float64]],
    *,
    clearance_m_: float,
) -> float:
    """Length of the shortest path from start to goal keeping clearance_m_ from every polygon
    (inf if there is none). polygons: each (k, 2) float64 vertices in metres."""
    polys = [np.asarray(p, dtype=np.float64) for p in polygons]
    a, b = _edges(polys)
    need = clearance_m_ * math.cos(math.pi / ARC_POINTS) - 1e-9
    ends = np.array([start_xy_m, goal_xy_m], dtype=np.float64)
    end_need = [min(need, clearance_m(e, polys) - 1e-9) for e in ends]
    angles = np.linspace(0.0, 2.0 * math.pi, ARC_POINTS, endpoint=False)
    ring = clearance_m_ * np.column_stack((np.cos(angles), np.sin(angles)))
    cand = np.concatenate([v + ring for v in a])
    # Nodes where a robot may stand: clear of every polygon (and not inside one).
    node_clear = _segment_distances(cand, cand, a, b).min(axis=1)
    cand = cand[node_clear >= need]
    cand = cand[[not _inside_any(c, polys) for c in cand]]
    nodes = np.concatenate([ends, cand])
    n = nodes.shape[0]
    i, j = np.triu_indices(n, k=1)
    dist = np.empty(i.size)
    for lo in range(0, i.size, 20_000):
        sl = slice(lo, lo + 20_000)
        dist[sl] = _segment_distances(nodes[i[sl]], nodes[j[sl]], a, b).min(axis=1)
    required = np.full(i.size, need)
    for k in (0, 1):
        touches = (i == k) | (j == k)
        required[touches] = np.minimum(required[touches], end_need[k])
    ok = dist >= required
    length = np.linalg.norm(nodes[i] - nodes[j], axis=1)
    graph: list[list[tuple[int, float]]] = [[] for _ in range(n)]
    for u, v, w in zip(i[ok], j[ok], length[ok], strict=True):
        graph[u].append((v, w))
        graph[v].append((u, w))
    best = np.full(n, math.inf)
    best[0] = 0.0
    heap = [(0.0, 0)]
    while heap:
        d, u = heapq.heappop(heap)
        if u == 1:
            return d
        if d > best[u]:
            continue
        for v, w in graph[u]:
            if d + w < best[v]:
                best[v] = d + w
                heapq.heappush(heap, (d + w, v))
    return math.inf
