"""Real laser logs as scan sources: CARMEN FLASER logs and BreezySLAM's URG-04LX logs.

Units are converted here, once: ranges to metres, bearings to radians, timestamps to seconds.
Every `LoggedScan.scan` is in the robot frame (`core.types.Scan`): no-return beams are +inf,
readings that are neither an echo nor a no-return (sensor error codes) are NaN.

CARMEN (the ACES log in shared/data/laser): `FLASER n r1..rn x y theta odom_x odom_y odom_theta
ipc_timestamp host logger_timestamp`; n readings over 180 degrees counter-clockwise from -90
degrees (1 degree apart for n = 180); readings >= 50 m are no-returns; the pose is the corrected
(x, y, theta); the stamp is ipc_timestamp; the laser sits at the robot centre
(`robot_frontlaser_offset 0.0`). Other lines (PARAM, ODOM, NEFF, comments) are skipped.

BreezySLAM (`exp2.dat`, the Paris Mines "MinesRover"): one scan per line of whitespace-separated
numbers; field 0 the timestamp in microseconds, fields 2 and 3 the left and right wheel encoder
counts, fields 24 to the second-to-last 682 Hokuyo URG-04LX distances in millimetres over 240
degrees counter-clockwise from -120 degrees (angle of reading i: -120 + i * 240 / 681 degrees,
as in BreezySLAM's coreslam.c), 0 = no return; the last field is not a range. Readings 1..19 mm
are URG-04LX error codes (its minimum range is 20 mm) and become NaN.

Poses for the BreezySLAM log: BreezySLAM's own example (examples/mines.py, class Rover) documents
the robot: wheel radius 77 mm, half axle 165 mm, ticks converted as ticks * 180 / 2000 degrees
and fed to `WheeledVehicle.computePoseChange` (dxy = r (dphi_l + dphi_r), dtheta =
r / half_axle (dphi_r - dphi_l)). That is exactly standard differential-drive odometry with
2,000 ticks per wheel revolution, which `wheel_odometry` integrates (midpoint heading) from
(0, 0, 0) at the first scan. The same example declares the laser as URG04LX(70, 145): 145 mm is
the "forward/backward offset of laser motor from robot center"; we take it as forward
(`origin_xy_m = (0.145, 0.0)`, a keyword of `read_breezyslam`). The detection margin (70 rays
ignored at each edge by BreezySLAM) is not applied: those beams are mostly zeros anyway.
"""

from __future__ import annotations

import dataclasses
import gzip
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from core.angles import wrap
from core.types import Pose2D, Scan
from hardware.device import DeviceBase

# CARMEN FLASER
CARMEN_LASER_TAG = "FLASER"
CARMEN_NO_RETURN_M = 50.0
CARMEN_FOV_RAD = math.pi
CARMEN_FIELDS_AFTER_RANGES = 7  # x y theta odom_x odom_y odom_theta ipc_timestamp (host, ...)

# BreezySLAM / Hokuyo URG-04LX
URG_N_BEAMS = 682
URG_FOV_RAD = math.radians(240.0)
URG_ANGLE_MIN_RAD = -0.5 * URG_FOV_RAD
URG_RANGE_MAX_M = 5.6
URG_RANGE_MIN_M = 0.02
URG_FIRST_RANGE_FIELD = 24
URG_LEFT_TICKS_FIELD = 2
URG_RIGHT_TICKS_FIELD = 3
URG_N_FIELDS = URG_FIRST_RANGE_FIELD + URG_N_BEAMS + 1
MINES_ROVER_WHEEL_RADIUS_M = 0.077
MINES_ROVER_HALF_AXLE_M = 0.165
MINES_ROVER_TICKS_PER_REV = 2000
MINES_LASER_OFFSET_M = 0.145


class LogFormatError(ValueError):
    """A log line is not what its format says; the message names file:line and the expectation."""


@dataclass(frozen=True, slots=True)
class LoggedScan:
    """One scan of a log: stamp_s in the log's clock, the robot pose (world frame) if known."""

    stamp_s: float
    pose: Pose2D | None
    scan: Scan


def _open_text(path: Path) -> Iterator[str]:
    with path.open("rb") as raw:
        gzipped = raw.read(2) == b"\x1f\x8b"
    if gzipped:
        with gzip.open(path, "rt", encoding="ascii", errors="replace") as f:
            yield from f
    else:
        with path.open("rt", encoding="ascii", errors="replace") as f:
            yield from f


def _floats(tokens: Sequence[str], *, where: str, what: str) -> NDArray[np.float64]:
    try:
        return np.array([float(t) for t in tokens], dtype=np.float64)
    except ValueError as exc:
        raise LogFormatError(f"{where}: expected {what}, got {exc}") from None


def read_carmen(path: str | Path) -> list[LoggedScan]:
    """All FLASER scans of a CARMEN log (gzip or plain text), oldest first.

    Raises LogFormatError naming file:line when a FLASER line is malformed.
    """
    path = Path(path)
    out: list[LoggedScan] = []
    for lineno, line in enumerate(_open_text(path), start=1):
        tokens = line.split()
        if not tokens or tokens[0] != CARMEN_LASER_TAG:
            continue
        where = f"{path}:{lineno}"
        try:
            n = int(tokens[1]) if len(tokens) > 1 else -1
        except ValueError:
            n = -1
        if n <= 1:
            raise LogFormatError(
                f"{where}: expected 'FLASER n r1..rn x y theta ...' with an integer beam count "
                f"n >= 2, got {tokens[1] if len(tokens) > 1 else 'nothing'!r}"
            )
        needed = 2 + n + CARMEN_FIELDS_AFTER_RANGES
        if len(tokens) < needed:
            raise LogFormatError(
                f"{where}: expected at least {needed} fields for {n} ranges "
                "(FLASER n r1..rn x y theta odom_x odom_y odom_theta ipc_timestamp), "
                f"got {len(tokens)}"
            )
        ranges = _floats(tokens[2 : 2 + n], where=where, what=f"{n} ranges in metres")
        tail = _floats(
            tokens[2 + n : needed],
            where=where,
            what="x y theta odom_x odom_y odom_theta ipc_timestamp as numbers",
        )
        ranges = np.where(ranges >= CARMEN_NO_RETURN_M, np.inf, ranges)
        # Even n: n beams of fov / n starting at -fov / 2 (180 -> 1 deg, -90..+89);
        # odd n: both ends included (181 -> 1 deg, -90..+90).
        inc = CARMEN_FOV_RAD / (n - 1) if n % 2 else CARMEN_FOV_RAD / n
        stamp_s = float(tail[6])
        scan = Scan(
            stamp_s=stamp_s,
            angle_min_rad=-0.5 * CARMEN_FOV_RAD,
            angle_increment_rad=inc,
            ranges_m=ranges,
            range_max_m=CARMEN_NO_RETURN_M,
        )
        pose = Pose2D(float(tail[0]), float(tail[1]), wrap(float(tail[2])))
        out.append(LoggedScan(stamp_s=stamp_s, pose=pose, scan=scan))
    return out


def wheel_odometry(
    left_ticks: NDArray[np.float64],
    right_ticks: NDArray[np.float64],
    *,
    wheel_radius_m: float = MINES_ROVER_WHEEL_RADIUS_M,
    half_axle_m: float = MINES_ROVER_HALF_AXLE_M,
    ticks_per_rev: int = MINES_ROVER_TICKS_PER_REV,
) -> list[Pose2D]:
    """Differential-drive dead reckoning from cumulative encoder counts, from (0, 0, 0).

    left_ticks, right_ticks: (n,) cumulative counts per scan. Returns n poses; step k moves
    ds = r (dphi_l + dphi_r) / 2 along the midpoint heading and turns r (dphi_r - dphi_l) /
    (2 half_axle), with dphi = 2 pi dticks / ticks_per_rev.
    """
    left = np.asarray(left_ticks, dtype=np.float64)
    right = np.asarray(right_ticks, dtype=np.float64)
    rad_per_tick = 2.0 * math.pi / ticks_per_rev
    dl = np.diff(left) * rad_per_tick * wheel_radius_m
    dr = np.diff(right) * rad_per_tick * wheel_radius_m
    ds = 0.5 * (dl + dr)
    dtheta = (dr - dl) / (2.0 * half_axle_m)
    heading = np.concatenate(([0.0], np.cumsum(dtheta)))
    mid = heading[:-1] + 0.5 * dtheta
    x = np.concatenate(([0.0], np.cumsum(ds * np.cos(mid))))
    y = np.concatenate(([0.0], np.cumsum(ds * np.sin(mid))))
    return [
        Pose2D(float(a), float(b), wrap(float(c))) for a, b, c in zip(x, y, heading, strict=True)
    ]


def read_breezyslam(
    path: str | Path, *, laser_offset_xy_m: tuple[float, float] = (MINES_LASER_OFFSET_M, 0.0)
) -> list[LoggedScan]:
    """All scans of a BreezySLAM URG-04LX log, with poses from the MinesRover wheel odometry.

    Raises LogFormatError naming file:line when a line does not have 707 numeric fields.
    """
    path = Path(path)
    stamps: list[float] = []
    ticks: list[tuple[float, float]] = []
    scans_mm: list[NDArray[np.float64]] = []
    for lineno, line in enumerate(_open_text(path), start=1):
        tokens = line.split()
        if not tokens:
            continue
        where = f"{path}:{lineno}"
        if len(tokens) != URG_N_FIELDS:
            raise LogFormatError(
                f"{where}: expected {URG_N_FIELDS} fields (timestamp_us, ?, left ticks, "
                f"right ticks, ..., {URG_N_BEAMS} ranges in mm from field "
                f"{URG_FIRST_RANGE_FIELD}, one trailing field), got {len(tokens)}"
            )
        head = _floats(tokens[:URG_FIRST_RANGE_FIELD], where=where, what="numeric header fields")
        mm = _floats(
            tokens[URG_FIRST_RANGE_FIELD : URG_FIRST_RANGE_FIELD + URG_N_BEAMS],
            where=where,
            what=f"{URG_N_BEAMS} ranges in millimetres",
        )
        stamps.append(float(head[0]) * 1e-6)
        ticks.append((float(head[URG_LEFT_TICKS_FIELD]), float(head[URG_RIGHT_TICKS_FIELD])))
        scans_mm.append(mm)
    if not stamps:
        return []
    t = np.array(ticks)
    poses = wheel_odometry(t[:, 0], t[:, 1])
    inc = URG_FOV_RAD / (URG_N_BEAMS - 1)
    out: list[LoggedScan] = []
    for stamp_s, pose, mm in zip(stamps, poses, scans_mm, strict=True):
        ranges = mm * 1e-3
        ranges = np.where(mm == 0.0, np.inf, ranges)
        ranges = np.where((mm > 0.0) & (ranges < URG_RANGE_MIN_M), np.nan, ranges)
        scan = Scan(
            stamp_s=stamp_s,
            angle_min_rad=URG_ANGLE_MIN_RAD,
            angle_increment_rad=inc,
            ranges_m=ranges,
            range_max_m=URG_RANGE_MAX_M,
            range_min_m=URG_RANGE_MIN_M,
            origin_xy_m=laser_offset_xy_m,
        )
        out.append(LoggedScan(stamp_s=stamp_s, pose=pose, scan=scan))
    return out


class LogScanSource(DeviceBase):
    """Replays logged scans as a `hardware.interfaces.ScanSource` on the loop's clock.

    Stamps are re-based so that the first scan is at time_offset_s; `read_scan(now_s)` returns
    the newest scan stamped <= now_s that is newer than the last one returned (older unread
    scans are skipped, as a driver that keeps only the latest revolution would), its stamp_s
    set to the re-based time.
    """

    def __init__(
        self,
        scans: Sequence[LoggedScan],
        *,
        time_offset_s: float = 0.0,
        name: str = "laser log",
    ) -> None:
        super().__init__(name)
        self._scans = list(scans)
        t0 = self._scans[0].stamp_s if self._scans else 0.0
        self._stamps_s = np.array([s.stamp_s - t0 + time_offset_s for s in self._scans])
        if np.any(np.diff(self._stamps_s) < 0.0):
            raise ValueError(f"{name}: scan stamps must not decrease")
        self._next = 0
        self._last_pose: Pose2D | None = None

    def last_pose(self) -> Pose2D | None:
        """The logged pose of the scan last returned by `read_scan` (None if none or unknown)."""
        return self._last_pose

    def poses(self) -> list[tuple[float, Pose2D]]:
        """(re-based stamp_s, pose) of every scan with a known pose, oldest first."""
        return [
            (float(t), s.pose)
            for t, s in zip(self._stamps_s, self._scans, strict=True)
            if s.pose is not None
        ]

    def read_scan(self, now_s: float) -> Scan | None:
        if not self.is_open:
            raise RuntimeError(f"{self.name}: read_scan() before open()")
        k = int(np.searchsorted(self._stamps_s, now_s, side="right")) - 1
        if k < self._next:
            return None
        self._next = k + 1
        stamp_s = float(self._stamps_s[k])
        self._last_sample_s = stamp_s
        self._last_pose = self._scans[k].pose
        return dataclasses.replace(self._scans[k].scan, stamp_s=stamp_s)
