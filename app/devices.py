"""Choosing the loop's four devices: the simulated twins or real serial drivers.

A device is named `sim` or `DRIVER:PORT`, e.g. `--emg myo:/dev/ttyACM0`, `--gestures
myo:/dev/ttyACM1`, `--lidar rplidar:/dev/ttyUSB0`, `--base roboclaw:/dev/ttyACM2`. Driver
settings come from the config's `[hardware]` table (`HardwareParams`). An unknown driver or a
port that does not exist fails at start with one line naming the device and the port.

Real drivers stamp their samples with the loop's clock: pass the clock the loop runs on (the
console's runner) through `LateClock`, which can be bound after the runner exists.
"""

from __future__ import annotations

import enum
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from app.errors import UserError
from core.kinematics import MecanumGeometry
from hardware.interfaces import Base, EmgSource, GestureSource, ScanSource
from hardware.myo.driver import MyoDriver, MyoRole
from hardware.roboclaw.driver import RoboClawBase
from hardware.rplidar.driver import MotorControl, RplidarDriver


class DeviceRole(enum.Enum):
    EMG = "emg"
    GESTURES = "gestures"
    LIDAR = "lidar"
    BASE = "base"


# Which drivers can fill which role.
DRIVERS: dict[DeviceRole, tuple[str, ...]] = {
    DeviceRole.EMG: ("sim", "myo"),
    DeviceRole.GESTURES: ("sim", "myo"),
    DeviceRole.LIDAR: ("sim", "rplidar"),
    DeviceRole.BASE: ("sim", "roboclaw"),
}


ROBOCLAW_BAUDRATES = (2400, 9600, 19200, 38400, 57600, 115200, 230400, 460800)
"""The packet-serial baud rates a RoboClaw can be set to."""


@dataclass(frozen=True, slots=True)
class HardwareParams:
    """Settings of the real drivers (config section `[hardware]`)."""

    myo_emg_mac: str = ""  # "" = the first Myo found on that dongle
    myo_gestures_mac: str = ""
    myo_connect_timeout_s: float = 5.0
    rplidar_baudrate: int = 115200  # 256000 for A3 / S1
    rplidar_motor: str = "dtr"  # "dtr" (A1) or "pwm" (A2-type accessory board)
    rplidar_mount_xy_m: tuple[float, float] = (0.0, 0.0)  # each -5 .. 5 m from the centre
    rplidar_mount_yaw_rad: float = 0.0  # -2 pi .. 2 pi
    rplidar_beams: int = 720
    roboclaw_front_address: int = 0x80
    roboclaw_rear_address: int = 0x81
    roboclaw_counts_per_rev: float = 1440.0  # 1 .. 1e6 encoder counts per wheel turn
    roboclaw_baudrate: int = 38400  # one of the controller's packet-serial rates
    roboclaw_serial_timeout_s: float = 0.5

    def __post_init__(self) -> None:
        if self.rplidar_motor not in ("dtr", "pwm"):
            raise ValueError(f"rplidar_motor: expected 'dtr' or 'pwm', got {self.rplidar_motor!r}")
        if self.rplidar_baudrate not in (115200, 256000, 460800, 1000000):
            raise ValueError(
                f"rplidar_baudrate: expected 115200, 256000, 460800 or 1000000, "
                f"got {self.rplidar_baudrate}"
            )
        for name in ("roboclaw_front_address", "roboclaw_rear_address"):
            value = getattr(self, name)
            if not 0x80 <= value <= 0x87:
                raise ValueError(f"{name}: expected 0x80 .. 0x87 (128 .. 135), got {value}")
        if self.roboclaw_front_address == self.roboclaw_rear_address:
            raise ValueError("roboclaw_rear_address: must differ from roboclaw_front_address")
        if not 1.0 <= self.roboclaw_counts_per_rev <= 1e6:
            raise ValueError(
                f"roboclaw_counts_per_rev: expected 1 .. 1e6, got {self.roboclaw_counts_per_rev}"
            )
        if self.roboclaw_baudrate not in ROBOCLAW_BAUDRATES:
            raise ValueError(
                f"roboclaw_baudrate: expected one of {', '.join(map(str, ROBOCLAW_BAUDRATES))}, "
                f"got {self.roboclaw_baudrate}"
            )
        if not -math.tau <= self.rplidar_mount_yaw_rad <= math.tau:
            raise ValueError(
                f"rplidar_mount_yaw_rad: expected -6.283 .. 6.283 rad, "
                f"got {self.rplidar_mount_yaw_rad}"
            )
        for i, value in enumerate(self.rplidar_mount_xy_m):
            if not (math.isfinite(value) and -5.0 <= value <= 5.0):
                raise ValueError(f"rplidar_mount_xy_m[{i}]: expected -5 .. 5 m, got {value}")
        if not 0.1 <= self.roboclaw_serial_timeout_s <= 25.0:
            raise ValueError(
                "roboclaw_serial_timeout_s: expected 0.1 .. 25.0 s (the controller's range), "
                f"got {self.roboclaw_serial_timeout_s}"
            )
        if not 90 <= self.rplidar_beams <= 8000:
            raise ValueError(f"rplidar_beams: expected 90 .. 8000, got {self.rplidar_beams}")
        if not 0.5 <= self.myo_connect_timeout_s <= 60.0:
            raise ValueError(
                f"myo_connect_timeout_s: expected 0.5 .. 60 s, got {self.myo_connect_timeout_s}"
            )


@dataclass(frozen=True, slots=True)
class DeviceSpec:
    role: DeviceRole
    driver: str
    port: str | None = None

    @property
    def simulated(self) -> bool:
        return self.driver == "sim"

    def __str__(self) -> str:
        return self.driver if self.port is None else f"{self.driver}:{self.port}"


def parse_device(role: DeviceRole, text: str) -> DeviceSpec:
    """`sim` or `DRIVER:PORT` for one role; refuses an unknown driver or a missing port."""
    driver, sep, port = text.partition(":")
    allowed = DRIVERS[role]
    if driver not in allowed:
        raise UserError(
            f"--{role.value} {text}: unknown device (expected one of: "
            + ", ".join("sim" if d == "sim" else f"{d}:PORT" for d in allowed)
            + ")"
        )
    if driver == "sim":
        if sep:
            raise UserError(f"--{role.value} {text}: the simulator takes no port")
        return DeviceSpec(role, "sim")
    if not port:
        raise UserError(f"--{role.value} {text}: {driver} needs a port, e.g. {driver}:/dev/ttyACM0")
    return DeviceSpec(role, driver, port)


def check_port(spec: DeviceSpec) -> None:
    """A device path that does not exist is refused before any driver starts."""
    port = spec.port
    if port is None or "://" in port:  # pyserial URLs (loop://, socket://) are not files
        return
    if not os.path.exists(port):
        raise UserError(f"{spec.role.value}: {spec.driver} port {port} does not exist")


@dataclass(frozen=True, slots=True)
class DeviceSelection:
    """The device of each role; all simulated by default.

    Mixing is allowed for the operator's side only: EMG and gestures may each be real or
    simulated, but the lidar and the base are both real or both simulated, because the laser
    must see the world the base moves in (a real scan over a simulated robot, or a simulated
    scan over a real robot, would steer the robot by obstacles that are not there).
    """

    emg: DeviceSpec = field(default_factory=lambda: DeviceSpec(DeviceRole.EMG, "sim"))
    gestures: DeviceSpec = field(default_factory=lambda: DeviceSpec(DeviceRole.GESTURES, "sim"))
    lidar: DeviceSpec = field(default_factory=lambda: DeviceSpec(DeviceRole.LIDAR, "sim"))
    base: DeviceSpec = field(default_factory=lambda: DeviceSpec(DeviceRole.BASE, "sim"))

    def __post_init__(self) -> None:
        for role, spec in self.specs().items():
            if spec.role is not role:
                raise UserError(f"--{role.value}: got a {spec.role.value} device ({spec})")
        if self.lidar.simulated != self.base.simulated:
            real, sim = (self.lidar, self.base) if self.base.simulated else (self.base, self.lidar)
            raise UserError(
                f"--{real.role.value} {real} with a simulated {sim.role.value}: the lidar and the "
                "base must both be real or both simulated (the laser must see the world the base "
                f"moves in); give --{sim.role.value} too"
            )

    @classmethod
    def parse(
        cls,
        *,
        emg: str = "sim",
        gestures: str = "sim",
        lidar: str = "sim",
        base: str = "sim",
    ) -> DeviceSelection:
        return cls(
            parse_device(DeviceRole.EMG, emg),
            parse_device(DeviceRole.GESTURES, gestures),
            parse_device(DeviceRole.LIDAR, lidar),
            parse_device(DeviceRole.BASE, base),
        )

    def specs(self) -> dict[DeviceRole, DeviceSpec]:
        return {
            DeviceRole.EMG: self.emg,
            DeviceRole.GESTURES: self.gestures,
            DeviceRole.LIDAR: self.lidar,
            DeviceRole.BASE: self.base,
        }

    @property
    def all_simulated(self) -> bool:
        return all(s.simulated for s in self.specs().values())

    @property
    def world_simulated(self) -> bool:
        """The robot and what its laser sees come from the simulator."""
        return self.lidar.simulated and self.base.simulated

    def __str__(self) -> str:
        return " ".join(f"--{r.value} {s}" for r, s in self.specs().items())


class LateClock:
    """A clock whose source is bound later (drivers are built before the loop's runner)."""

    def __init__(self) -> None:
        self._fn: Callable[[], float] | None = None

    def bind(self, fn: Callable[[], float]) -> None:
        self._fn = fn

    def __call__(self) -> float:
        return self._fn() if self._fn is not None else 0.0


@dataclass
class RealDevices:
    """The drivers chosen for the roles that are not simulated (None where simulated)."""

    emg: EmgSource | None = None
    gestures: GestureSource | None = None
    lidar: ScanSource | None = None
    base: Base | None = None

    def all(self) -> list[Any]:
        return [d for d in (self.emg, self.gestures, self.lidar, self.base) if d is not None]

    def close(self) -> None:
        for device in reversed(self.all()):
            try:
                device.close()
            except Exception:  # closing must reach every device
                continue


def build_devices(
    specs: dict[DeviceRole, DeviceSpec],
    *,
    hardware: HardwareParams,
    geometry: MecanumGeometry,
    clock: Callable[[], float],
) -> RealDevices:
    """Construct (not open) the real drivers; two Myo roles on one port share one driver."""
    for spec in specs.values():
        if not spec.simulated:
            check_port(spec)
    out = RealDevices()
    emg, gst = specs.get(DeviceRole.EMG), specs.get(DeviceRole.GESTURES)

    def myo(spec: DeviceSpec, mac: str, role: MyoRole) -> MyoDriver:
        return MyoDriver(
            str(spec.port),
            mac=mac or None,
            role=role,
            clock=clock,
            timeout_s=hardware.myo_connect_timeout_s,
            name=str(spec),
        )

    if emg is not None and gst is not None and not emg.simulated and emg.port == gst.port:
        out.emg = out.gestures = myo(emg, hardware.myo_emg_mac, MyoRole.BOTH)
    else:
        if emg is not None and not emg.simulated:
            out.emg = myo(emg, hardware.myo_emg_mac, MyoRole.EMG)
        if gst is not None and not gst.simulated:
            out.gestures = myo(gst, hardware.myo_gestures_mac, MyoRole.GESTURES)
    lidar = specs.get(DeviceRole.LIDAR)
    if lidar is not None and not lidar.simulated:
        out.lidar = RplidarDriver(
            str(lidar.port),
            baudrate=hardware.rplidar_baudrate,
            motor=MotorControl(hardware.rplidar_motor),
            mount_xy_m=hardware.rplidar_mount_xy_m,
            mount_yaw_rad=hardware.rplidar_mount_yaw_rad,
            n_beams=hardware.rplidar_beams,
            clock=clock,
            name=str(lidar),
        )
    base = specs.get(DeviceRole.BASE)
    if base is not None and not base.simulated:
        out.base = RoboClawBase(
            str(base.port),
            front_address=hardware.roboclaw_front_address,
            rear_address=hardware.roboclaw_rear_address,
            geometry=geometry,
            counts_per_rev=hardware.roboclaw_counts_per_rev,
            baudrate=hardware.roboclaw_baudrate,
            serial_timeout_s=hardware.roboclaw_serial_timeout_s,
            clock=clock,
            name=str(base),
        )
    return out


def open_devices(devices: RealDevices) -> None:
    """Open every driver; on the first failure close the ones opened and raise one line."""
    opened: list[Any] = []
    for device in devices.all():
        if any(device is d for d in opened):
            continue
        try:
            device.open()
        except Exception as err:
            for d in reversed(opened):
                try:
                    d.close()
                except Exception:
                    continue
            name = getattr(device, "name", "device")
            text = str(err).removeprefix(f"{name}: ").splitlines()[0] if str(err) else repr(err)
            raise UserError(f"{name}: {text}") from None
        opened.append(device)
