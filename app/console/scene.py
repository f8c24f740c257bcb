"""The console page's scene: a top-down map shared by every client.

The robot (footprint, heading, the l_safe circle), the laser points, the costmap on a
world-fixed canvas, the closest obstacle B with its bearing theta_obs, the command line, the
actual and reference trails and, in the demo, the true robot and the true obstacle outlines.
Nodes are made once and moved or updated in place; only the UI thread calls `render`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

import numpy as np
import viser
from numpy.typing import NDArray

from app.console import draw
from app.console.page_params import PageParams
from app.console.runner import CostmapSnapshot, LoopRunner, Snapshot
from core.kinematics import MecanumGeometry
from core.types import Pose2D

Z_MAP_M = 0.0
Z_OVERLAY_M = 0.01
Z_ROBOT_M = 0.02

RGB = tuple[int, int, int]
COLOUR_SCAN: RGB = (230, 30, 30)
COLOUR_ROBOT: RGB = (20, 90, 200)
COLOUR_LSAFE: RGB = (240, 160, 0)
COLOUR_OBSTACLE: RGB = (220, 0, 120)
COLOUR_COMMAND: RGB = (255, 200, 0)
COLOUR_ACTUAL: RGB = (20, 90, 200)
COLOUR_REFERENCE: RGB = (40, 170, 60)
COLOUR_OUTLINE: RGB = (90, 90, 90)
COLOUR_TRUE_ROBOT: RGB = (150, 150, 150)
OBSTACLE_ARROW_M = 0.3


class SceneView:
    """The shared scene nodes on `server` and their refresh from snapshots."""

    def __init__(
        self,
        server: viser.ViserServer,
        *,
        geometry: MecanumGeometry,
        params: PageParams,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.server = server
        self.geometry = geometry
        self.params = params
        self._clock = clock
        self._lut = draw.costmap_lut()
        s = self.server
        if not self.params.environment_map:
            s.scene.configure_environment_map(None)
        s.scene.set_up_direction("+z")
        # a flat top-down map: shadow maps only cost software-rendered browsers their frame rate
        s.scene.configure_default_lights(enabled=True, cast_shadow=False)
        s.scene.world_axes.visible = False
        cam = s.initial_camera
        h = self.params.camera_height_m
        cx, cy = self.params.view_center_xy_m
        # Looking straight down z, with a tiny -y offset so that screen-up is +y, right is +x.
        cam.fov = math.radians(self.params.camera_fov_deg)
        cam.position = (cx, cy - 1e-3 * h, h)
        cam.look_at = (cx, cy, 0.0)
        sc = s.scene
        sc.add_grid(
            "/floor",
            40.0,
            40.0,
            plane="xy",
            cell_size=0.5,
            section_size=1.0,
            position=(0, 0, -0.005),
        )
        self._costmap: viser.ImageHandle | None = None  # added at the first snapshot
        self._costmap_nodes = 0
        self._robot = sc.add_frame("/robot", show_axes=False, position=(0.0, 0.0, Z_ROBOT_M))
        g = self.geometry
        corners = draw.footprint_corners(
            _ORIGIN_POSE, half_length_m=g.half_length_m, half_width_m=g.half_width_m
        )
        sc.add_line_segments(
            "/robot/footprint",
            draw.polyline_segments(corners, z_m=0.0, closed=True),
            COLOUR_ROBOT,
            thickness=0.025,
        )
        sc.add_arrows(
            "/robot/heading",
            draw.ray_segment((0.0, 0.0), 0.0, g.half_length_m + 0.1, z_m=0.0),
            COLOUR_ROBOT,
            shaft_radius=0.015,
            head_radius=0.04,
            head_length=0.08,
        )
        self._last_lsafe = math.nan
        self._add_lsafe(0.55)
        self._true_robot = sc.add_line_segments(
            "/world/true_robot",
            draw.polyline_segments(draw.circle_points((0.0, 0.0), 0.2, 32), z_m=0.0, closed=True),
            COLOUR_TRUE_ROBOT,
            thickness=0.01,
            visible=False,
        )
        # B and its theta_obs arrow hang from one frame at B turned by theta_obs, so a frame
        # moves them with a pose update instead of new arrow geometry.
        self._obstacle = sc.add_frame(
            "/obstacle", show_axes=False, position=(0.0, 0.0, Z_OVERLAY_M), visible=False
        )
        sc.add_icosphere("/obstacle/B", radius=0.05, color=COLOUR_OBSTACLE)
        sc.add_arrows(
            "/obstacle/theta_obs",
            draw.ray_segment((0.0, 0.0), 0.0, OBSTACLE_ARROW_M, z_m=0.0),
            COLOUR_OBSTACLE,
            shaft_radius=0.012,
            head_radius=0.035,
            head_length=0.07,
        )
        self._command = sc.add_line_segments(
            "/command/line",
            draw.command_line_segment((0.0, 0.0), 0.0, 1.0, z_m=Z_OVERLAY_M),
            COLOUR_COMMAND,
            thickness=0.02,
            visible=False,
        )
        self._scan_node: viser.PointCloudHandle | None = None
        self._last_scan: object = None
        self._trail_nodes: dict[str, viser.PointCloudHandle] = {}
        self._outlines_node: viser.LineSegmentsHandle | None = None
        self._last_outlines: tuple[NDArray[np.float64], ...] | None = None
        self._last_costmap_seq = -1
        self._last_costmap: CostmapSnapshot | None = None
        self._costmap_sent_mono = -math.inf
        self._canvas_anchor: tuple[int, int] | None = None
        self._canvas_shape: tuple[int, int] | None = None

    def _add_lsafe(self, radius_m: float) -> None:
        self._last_lsafe = radius_m
        self.server.scene.add_line_segments(
            "/robot/lsafe",
            draw.polyline_segments(
                draw.circle_points((0.0, 0.0), radius_m, 72), z_m=0.0, closed=True
            ),
            COLOUR_LSAFE,
            thickness=0.012,
        )

    def restart(self) -> None:
        """A new runner (a restarted or replayed loop): draw its first costmap whatever its seq."""
        self._last_costmap_seq = -1

    def render(self, snap: Snapshot, runner: LoopRunner, *, slow: bool) -> None:
        """Move the nodes to the snapshot; the trails and outlines only on slow frames."""
        rec = snap.record
        sc = self.server.scene
        pose = rec.pose
        self._robot.position = (pose.x_m, pose.y_m, Z_ROBOT_M)
        self._robot.wxyz = _yaw_quaternion(pose.heading_rad)
        lsafe = snap.planner_params.safe_distance_m
        if lsafe != self._last_lsafe:
            self._add_lsafe(lsafe)
        cm = snap.costmap
        now = self._clock()
        if (
            cm is not None
            and cm.seq != self._last_costmap_seq
            and now - self._costmap_sent_mono >= self.params.costmap_refresh_s
            and self._costmap_changed(cm)
        ):
            self._last_costmap_seq = cm.seq
            self._costmap_sent_mono = now
            self._render_costmap(cm)
        if (
            snap.scan is not None
            and snap.scan_pose is not None
            and snap.scan is not self._last_scan
        ):
            self._last_scan = snap.scan  # a new scan arrives at the lidar's rate, not per frame
            pts = draw.scan_points_world(snap.scan, snap.scan_pose)
            if pts.shape[0]:
                # one row per beam whatever the number of echoes: updated in place
                xyz = _pad_rows(
                    np.column_stack((pts, np.full(pts.shape[0], Z_OVERLAY_M))),
                    max(pts.shape[0], snap.scan.ranges_m.shape[0]),
                )
                if self._scan_node is None:
                    self._scan_node = sc.add_point_cloud(
                        "/scan", xyz, COLOUR_SCAN, point_size=0.04, point_shape="circle"
                    )
                else:
                    self._scan_node.points = xyz
        b = draw.obstacle_point_xy_m(pose, rec.closest_obstacle_m, rec.obstacle_bearing_rad)
        if b is None:
            self._obstacle.visible = False
        else:
            self._obstacle.position = (b[0], b[1], Z_OVERLAY_M)
            self._obstacle.wxyz = _yaw_quaternion(rec.obstacle_bearing_rad)
            self._obstacle.visible = True
        line = snap.command_line
        if line is None:
            self._command.visible = False
        else:
            self._command.points = draw.command_line_segment(
                (line.anchor_x_m, line.anchor_y_m),
                line.theta_mode_rad,
                self.params.command_line_half_length_m,
                z_m=Z_OVERLAY_M,
            ).astype(np.float32)
            self._command.visible = True
        if snap.true_pose is not None:
            tp = snap.true_pose
            self._true_robot.position = (tp.x_m, tp.y_m, Z_OVERLAY_M)
            self._true_robot.visible = True
        if slow:
            hist = runner.history()
            self._render_trails(hist, rec.t_s, runner.params.period_s)
            self._render_outlines(snap.world_polygons_m)

    def _render_costmap(self, cm: CostmapSnapshot) -> None:
        """Paint the window on a world-fixed canvas; the node moves only when the canvas is
        re-anchored, and is then re-created (blank until its texture decodes, never offset)."""
        res = cm.resolution_m
        window_cell = (round(cm.origin_xy_m[0] / res), round(cm.origin_xy_m[1] / res))
        margin = round(self.params.costmap_margin_m / res)
        ny, nx = cm.costs.shape
        canvas_shape = (ny + 2 * margin, nx + 2 * margin)
        anchor = draw.canvas_anchor(
            window_origin_cell=window_cell,
            window_shape=(ny, nx),
            canvas_shape=canvas_shape,
            anchor_cell=self._canvas_anchor if canvas_shape == self._canvas_shape else None,
        )
        rgba = draw.costmap_rgba(
            draw.paste_window(
                cm.costs,
                window_origin_cell=window_cell,
                canvas_shape=canvas_shape,
                anchor_cell=anchor,
            ),
            self._lut,
        )
        if self._costmap is None or anchor != self._canvas_anchor:
            cx, cy = draw.costmap_center_xy_m((anchor[0] * res, anchor[1] * res), canvas_shape, res)
            # A new node under a new name: re-adding "/costmap" in place shows the new texture
            # at the old canvas position in the browser (offset by the re-anchoring shift).
            if self._costmap is not None:
                self._costmap.remove()
            self._costmap_nodes += 1
            self._costmap = self.server.scene.add_image(
                f"/costmap/{self._costmap_nodes}",
                rgba,
                canvas_shape[1] * res,
                canvas_shape[0] * res,
                format="png",
                position=(cx, cy, Z_MAP_M),
                cast_shadow=False,
                receive_shadow=False,
            )
            self._canvas_anchor, self._canvas_shape = anchor, canvas_shape
        else:
            self._costmap.image = rgba

    def _costmap_changed(self, cm: CostmapSnapshot) -> bool:
        """Skip identical maps: each new texture restarts the browser's decode."""
        last = self._last_costmap
        self._last_costmap = cm
        return (
            last is None
            or last.origin_xy_m != cm.origin_xy_m
            or not np.array_equal(last.costs, cm.costs)
        )

    def _render_trails(
        self, hist: dict[str, NDArray[np.float64]], t_now_s: float, period_s: float
    ) -> None:
        """The actual and reference tails as one dot per tick (point clouds updated in place:
        a line node rebuilds its geometry and fringe pass in the browser on every change, which
        a software-rendered browser cannot afford at the UI rate). The reference is drawn as
        smaller dots on top, so both show where they part."""
        keep = hist["t_s"] >= t_now_s - self.params.trail_s
        rows = math.ceil(self.params.trail_s / period_s) + 1  # one a tick: a fixed shape
        for key, colour, name, size_m, z_m in (
            ("", COLOUR_ACTUAL, "/trail/actual", 0.035, Z_OVERLAY_M),
            ("ref_", COLOUR_REFERENCE, "/trail/reference", 0.018, Z_OVERLAY_M + 0.002),
        ):
            x, y = hist[f"{key}x_m"][keep], hist[f"{key}y_m"][keep]
            if x.size == 0:
                continue
            xyz = _pad_rows(np.column_stack((x, y, np.full(x.size, z_m))), rows)
            node = self._trail_nodes.get(name)
            if node is None:
                self._trail_nodes[name] = self.server.scene.add_point_cloud(
                    name, xyz, colour, point_size=size_m, point_shape="circle"
                )
            else:
                node.points = xyz

    def _render_outlines(self, polygons: Sequence[NDArray[np.float64]]) -> None:
        """Send the true outlines when they changed (a placed box, a moving obstacle)."""
        last = self._last_outlines
        if (
            last is not None
            and len(last) == len(polygons)
            and all(np.array_equal(a, b) for a, b in zip(last, polygons, strict=True))
        ):
            return
        self._last_outlines = tuple(polygons)
        if not polygons:
            if self._outlines_node is not None:
                self._outlines_node.visible = False
            return
        segs = np.concatenate(
            [draw.polyline_segments(p, z_m=Z_OVERLAY_M, closed=True) for p in polygons]
        ).astype(np.float32)
        if self._outlines_node is None:
            self._outlines_node = self.server.scene.add_line_segments(
                "/world/outlines", segs, COLOUR_OUTLINE, thickness=0.02
            )
        else:
            self._outlines_node.points = segs
            self._outlines_node.visible = True


def outline_shadow(client: viser.ClientHandle) -> viser.LineSegmentsHandle:
    """A hidden node under the shared outlines' name in one client's scene: that client no
    longer sees the true outlines (a view setting per client); remove it to show them again."""
    return client.scene.add_line_segments(
        "/world/outlines", np.zeros((1, 2, 3)), COLOUR_OUTLINE, visible=False
    )


def _pad_rows(xyz: NDArray[np.float64], rows: int) -> NDArray[np.float32]:
    """(n, 3) -> (rows, 3) float32: the newest `rows` points, padded at the front with copies of
    the oldest one. A node whose array keeps its shape is updated in place in the browser; a new
    shape re-creates its geometry (and, software-rendered, stalls the page for a frame)."""
    out = np.empty((rows, 3), dtype=np.float32)
    tail = xyz[-rows:]
    out[rows - tail.shape[0] :] = tail
    out[: rows - tail.shape[0]] = tail[0]
    return out


def _yaw_quaternion(yaw_rad: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of a rotation by yaw_rad about +z."""
    return (math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad))


_ORIGIN_POSE = Pose2D(0.0, 0.0, 0.0)
