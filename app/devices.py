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
from core.params import ParamError, check_params, param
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


RPLIDAR_BAUDRATES = (115200, 256000, 460800, 1000000)
"""The baud rates of the RPLIDAR models (115200: A1 / A2, 256000: A3 / S1, ...)."""


_ORIGIN = (0.0, 0.0)
_TAU = math.tau


@dataclass(frozen=True, slots=True)
class HardwareParams:
    """Settings of the real drivers (config section `[hardware]`)."""

    myo_emg_mac: str = param("", doc='the EMG armband\'s address, "" = the first Myo found')
    myo_gestures_mac: str = param("", doc='the gesture armband\'s address, "" = the first found')
    myo_connect_timeout_s: float = param(5.0, ge=0.5, le=60.0, unit="s", doc="Myo search time")
    rplidar_baudrate: int = param(
        115200, choices=RPLIDAR_BAUDRATES, unit="baud", doc="the laser's rate (A3, S1: 256000)"
    )
    rplidar_motor: str = param("dtr", choices=("dtr", "pwm"), doc="dtr (A1) or pwm (A2 board)")
    rplidar_mount_xy_m: tuple[float, float] = param(
        _ORIGIN, ge=-5.0, le=5.0, unit="m", doc="on the robot"
    )
    rplidar_mount_yaw_rad: float = param(0.0, ge=-_TAU, le=_TAU, unit="rad", doc="mount yaw")
    rplidar_beams: int = param(720, ge=90, le=8000, doc="beams per revolution (resampled)")
    # packet-serial addresses, 0x80 .. 0x87
    roboclaw_front_address: int = param(0x80, ge=0x80, le=0x87, doc="front controller")
    roboclaw_rear_address: int = param(0x81, ge=0x80, le=0x87, doc="rear controller")
    roboclaw_counts_per_rev: float = param(
        1440.0, ge=1.0, le=1e6, unit="counts", doc="per wheel turn"
    )
    roboclaw_baudrate: int = param(
        38400, choices=ROBOCLAW_BAUDRATES, unit="baud", doc="packet serial"
    )
    # the controllers stop the wheels after this much silence (the controller's range)
    roboclaw_serial_timeout_s: float = param(0.5, ge=0.1, le=25.0, unit="s", doc="serial timeout")

    def __post_init__(self) -> None:
        check_params(self)
        if self.roboclaw_front_address == self.roboclaw_rear_address:
            raise ParamError(
                "roboclaw_rear_address",
                f"expected another address than roboclaw_front_address "
                f"({self.roboclaw_front_address}), got {self.roboclaw_rear_address}",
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
