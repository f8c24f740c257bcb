"""Data that flows between the stages: samples in, decisions out. All frozen, all SI units."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True, slots=True)
class Pose2D:
    """A planar pose in the global (odometry) frame: x forward at start, y left, CCW positive."""

    x_m: float
    y_m: float
    heading_rad: float = 0.0


@dataclass(frozen=True, slots=True)
class Twist2D:
    """Body velocity: vx_mps / vy_mps along the robot's x / y axes, wz_radps about z."""

    vx_mps: float = 0.0
    vy_mps: float = 0.0
    wz_radps: float = 0.0

    @staticmethod
    def zero() -> Twist2D:
        return Twist2D(0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True, eq=False)
class Scan:
    """One 2D laser revolution, already in the robot frame.

    ranges_m: (n_beams,) float64, beam i at bearing angle_min_rad + i * angle_increment_rad in
    the robot frame (mounting yaw folded in). Invalid returns are NaN, inf, <= 0 or >= range_max_m.
    origin_xy_m: the laser's position in the robot frame (mounting offset).
    """

    stamp_s: float
    angle_min_rad: float
    angle_increment_rad: float
    ranges_m: NDArray[np.float64]
    range_max_m: float
    range_min_m: float = 0.0
    origin_xy_m: tuple[float, float] = (0.0, 0.0)

    @property
    def n_beams(self) -> int:
        return int(self.ranges_m.shape[0])

    def angles_rad(self) -> NDArray[np.float64]:
        """(n_beams,) beam bearings in the robot frame."""
        return np.asarray(
            self.angle_min_rad + self.angle_increment_rad * np.arange(self.n_beams),
            dtype=np.float64,
        )

    def valid_mask(self) -> NDArray[np.bool_]:
        """(n_beams,) True where the beam returned an echo inside (range_min_m, range_max_m)."""
        r = self.ranges_m
        with np.errstate(invalid="ignore"):
            return np.isfinite(r) & (r > max(self.range_min_m, 0.0)) & (r < self.range_max_m)


EmgSamples = NDArray[np.int16] | NDArray[np.float64]
"""Raw EMG in a source's units: int16 for the Myo, float64 for an amplifier."""


@dataclass(frozen=True, slots=True, eq=False)
class EmgChunk:
    """Raw EMG samples that arrived since the last read.

    stamps_s: (n,) float64 sample times in the loop's clock; samples: (n, n_channels) raw
    values in the source's units: int16 for the Myo (int8 range -128..127, widened so sums
    cannot overflow), float64 for an amplifier (volts, microvolts; see the source's
    `stream_info()`).
    """

    stamps_s: NDArray[np.float64]
    samples: EmgSamples

    @staticmethod
    def empty(n_channels: int = 8) -> EmgChunk:
        return EmgChunk(np.zeros(0), np.zeros((0, n_channels), dtype=np.int16))

    def __len__(self) -> int:
        return int(self.stamps_s.shape[0])


class Gesture(enum.Enum):
    """The Myo's five poses plus rest (names as the Myo SDK spells them)."""

    REST = "rest"
    FIST = "fist"
    FINGERS_SPREAD = "fingers_spread"
    WAVE_IN = "wave_in"
    WAVE_OUT = "wave_out"
    DOUBLE_TAP = "double_tap"


class GestureOrigin(enum.Enum):
    """Where a gesture came from (shown on the console)."""

    ARMBAND = "armband pose"
    CLASSIFIER = "classifier"
    BUTTON = "on-screen button"
    SCRIPT = "script"


@dataclass(frozen=True, slots=True)
class GestureEvent:
    stamp_s: float
    gesture: Gesture
    origin: GestureOrigin


@dataclass(frozen=True, slots=True)
class Odometry:
    """The base's estimate of its pose and body twist at stamp_s."""

    stamp_s: float
    pose: Pose2D
    twist: Twist2D = field(default_factory=Twist2D.zero)
