"""Choosing the loop's four devices: the simulated twins, serial drivers, LSL streams, ROS 2.

A device is named `sim` or `DRIVER:PORT`:

- `--emg myo:PORT`, `--gestures myo:PORT`: a Myo armband through its BLED112 dongle;
- `--emg cyton:PORT`: an OpenBCI Cyton (8 channels in volts at 250 Hz; the gain in
  `[hardware] cyton_gain`);
- `--emg lsl[:QUERY]`, `--gestures lsl[:QUERY]`: an amplifier's stream on Lab Streaming Layer
  (QUERY: name=X, type=X, source_id=X or an LSL predicate; empty: the first `type='EMG'`); the
  gesture role runs the trainable classifier on that stream's raw EMG;
- `--lidar rplidar:PORT`, `--base roboclaw:PORT`;
- `--lidar ros2[:TOPIC]` (default `scan`), `--base ros2[:CMD,ODOM]` (defaults `cmd_vel`,
  `odom`): a ROS 2 robot over DDS, both roles on one participant (`[hardware.ros2]`).

Driver settings come from the config's `[hardware]` table (`HardwareParams`). An unknown driver,
a malformed topic or query, or a port that does not exist fails at start with one line naming
the device. Nothing here touches a port or the network before `open_devices`.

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
from core.gestures import GestureParams
from core.kinematics import MecanumGeometry
from core.params import ParamError, check_params, param
from hardware.cyton.codec import DEFAULT_GAIN as CYTON_DEFAULT_GAIN
from hardware.cyton.codec import GAINS as CYTON_GAINS
from hardware.cyton.driver import CytonDriver
from hardware.interfaces import Base, EmgSource, GestureSource, ScanSource
from hardware.lsl.gestures import lsl_classifier_source
from hardware.lsl.inlet import LslEmgSource
from hardware.lsl.streams import lsl_predicate
from hardware.myo.driver import MyoDriver, MyoRole
from hardware.roboclaw.driver import RoboClawBase
from hardware.ros2 import devices as ros2
from hardware.ros2.codec import Mount2D
from hardware.ros2.devices import Ros2Devices, Ros2Params
from hardware.ros2.names import Ros2NameError
from hardware.rplidar.driver import MotorControl, RplidarDriver


class DeviceRole(enum.Enum):
    EMG = "emg"
    GESTURES = "gestures"
    LIDAR = "lidar"
    BASE = "base"


# Which drivers can fill which role.
DRIVERS: dict[DeviceRole, tuple[str, ...]] = {
    DeviceRole.EMG: ("sim", "myo", "cyton", "lsl"),
    DeviceRole.GESTURES: ("sim", "myo", "lsl"),
    DeviceRole.LIDAR: ("sim", "rplidar", "ros2"),
    DeviceRole.BASE: ("sim", "roboclaw", "ros2"),
}

NETWORK_DRIVERS = ("lsl", "ros2")
"""Drivers named by a stream or topic rather than a port; the part after ':' is optional."""

_SPEC_FORMS: dict[tuple[str, DeviceRole], str] = {
    ("lsl", DeviceRole.EMG): "lsl[:QUERY]",
    ("lsl", DeviceRole.GESTURES): "lsl[:QUERY]",
    ("ros2", DeviceRole.LIDAR): "ros2[:TOPIC]",
    ("ros2", DeviceRole.BASE): "ros2[:CMD,ODOM]",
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
    # the ADS1299's programmable gain the Cyton is set to (24 after a reset): counts -> volts
    cyton_gain: int = param(CYTON_DEFAULT_GAIN, choices=CYTON_GAINS, doc="the Cyton's gain")
    ros2: Ros2Params = param(Ros2Params(), doc="ROS 2 robots over DDS ([hardware.ros2])")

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


def _form(driver: str, role: DeviceRole) -> str:
    default = "sim" if driver == "sim" else f"{driver}:PORT"
    return _SPEC_FORMS.get((driver, role), default)


def parse_device(role: DeviceRole, text: str) -> DeviceSpec:
    """`sim` or `DRIVER:PORT` for one role; refuses an unknown driver, a missing port, or a
    malformed LSL query or ROS 2 topic (checked here, before anything is opened)."""
    driver, sep, port = text.partition(":")
    allowed = DRIVERS[role]
    if driver not in allowed:
        raise UserError(
            f"--{role.value} {text}: unknown device (expected one of: "
            + ", ".join(_form(d, role) for d in allowed)
            + ")"
        )
    if driver == "sim":
        if sep:
            raise UserError(f"--{role.value} {text}: the simulator takes no port")
        return DeviceSpec(role, "sim")
    if driver in NETWORK_DRIVERS:
        spec = DeviceSpec(role, driver, port or None)
        _check_network_spec(spec, text)
        return spec
    if not port:
        raise UserError(f"--{role.value} {text}: {driver} needs a port, e.g. {driver}:/dev/ttyACM0")
    return DeviceSpec(role, driver, port)


def _check_network_spec(spec: DeviceSpec, text: str) -> None:
    try:
        if spec.driver == "lsl":
            lsl_predicate(spec.port or "")
        elif spec.role is DeviceRole.LIDAR:
            ros2.lidar_topic(spec.port)
        else:
            ros2.base_topics(spec.port)
    except ValueError as err:  # Ros2NameError is one
        raise UserError(
            f"--{spec.role.value} {text}: {str(err).removeprefix(text + ': ')}"
        ) from None


def check_port(spec: DeviceSpec) -> None:
    """A device path that does not exist is refused before any driver starts."""
    port = spec.port
    if spec.driver in NETWORK_DRIVERS or port is None or "://" in port:
        return  # streams and topics are found on the network; pyserial URLs are not files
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
    """The drivers chosen for the roles that are not simulated (None where simulated).

    ros2: the ROS 2 lidar and base share one participant (with the console's state publisher);
    they are opened and closed together through it, the base first on close (zero on
    /cmd_vel before the participant leaves the domain)."""

    emg: EmgSource | None = None
    gestures: GestureSource | None = None
    lidar: ScanSource | None = None
    base: Base | None = None
    ros2: Ros2Devices | None = None

    def all(self) -> list[Any]:
        """What to open and close, in opening order: each device once, the ROS 2 roles as
        their shared `Ros2Devices`."""
        shared = () if self.ros2 is None else (self.ros2.lidar, self.ros2.base)
        out: list[Any] = []
        for device in (self.emg, self.gestures, self.lidar, self.base):
            if device is None or any(device is d for d in shared) or any(device is d for d in out):
                continue
            out.append(device)
        if self.ros2 is not None:
            out.append(self.ros2)
        return out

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
    gestures: GestureParams | None = None,
) -> RealDevices:
    """Construct (not open) the real drivers; two Myo roles on one port share one driver, the
    ROS 2 roles one participant. gestures: the classifier's post-processing and command map for
    `--gestures lsl`."""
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

    if (
        emg is not None
        and gst is not None
        and emg.driver == gst.driver == "myo"
        and (emg.port == gst.port)
    ):
        out.emg = out.gestures = myo(emg, hardware.myo_emg_mac, MyoRole.BOTH)
    else:
        if emg is not None and emg.driver == "myo":
            out.emg = myo(emg, hardware.myo_emg_mac, MyoRole.EMG)
        if gst is not None and gst.driver == "myo":
            out.gestures = myo(gst, hardware.myo_gestures_mac, MyoRole.GESTURES)
    if emg is not None and emg.driver == "lsl":
        out.emg = LslEmgSource(emg.port or "", clock=clock, name=str(emg))
    if emg is not None and emg.driver == "cyton":
        out.emg = CytonDriver(str(emg.port), clock=clock, name=str(emg), gain=hardware.cyton_gain)
    if gst is not None and gst.driver == "lsl":
        post = gestures if gestures is not None else GestureParams()
        out.gestures = lsl_classifier_source(
            gst.port or "", clock=clock, post=post.post(), command_map=post.command_map()
        )
    lidar = specs.get(DeviceRole.LIDAR)
    if lidar is not None and lidar.driver == "rplidar":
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
    if base is not None and base.driver == "roboclaw":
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
    use_lidar = lidar is not None and lidar.driver == "ros2"
    use_base = base is not None and base.driver == "ros2"
    if use_lidar or use_base:
        try:
            out.ros2 = ros2.build_devices(
                hardware.ros2,
                lidar_port=lidar.port if lidar is not None else None,
                base_port=base.port if base is not None else None,
                use_lidar=use_lidar,
                use_base=use_base,
                mount=Mount2D(hardware.rplidar_mount_xy_m, hardware.rplidar_mount_yaw_rad),
                clock=clock,
            )
        except Ros2NameError as err:
            raise UserError(f"ROS 2: {err}") from None
        if out.ros2.lidar is not None:
            out.lidar = out.ros2.lidar
        if out.ros2.base is not None:
            out.base = out.ros2.base
    return out


def health_details(devices: RealDevices) -> dict[str, str]:
    """Device name -> one line for the console's health row: what a ROS 2 source refused and
    why, an LSL stream's lost samples and reconnects, a Cyton's lost packets."""
    out: dict[str, str] = {}
    for device in (devices.emg, devices.gestures, devices.lidar, devices.base):
        if device is None:
            continue
        name = str(getattr(device, "name", ""))
        emg = getattr(device, "emg", None)  # a classifier source: its stream's health
        if isinstance(emg, LslEmgSource):
            device, name = emg, name or emg.name
        text = _health_text(device)
        if text:
            out[name] = text
    return out


def _health_text(device: Any) -> str:
    if isinstance(device, LslEmgSource):
        st = device.stats
        text = f"{st.samples} samples, {st.lost_samples} lost, {st.reconnects} reconnects"
        if not st.connected:
            text += "; disconnected"
        return text + (f"; {st.last_error}" if st.last_error else "")
    if isinstance(device, CytonDriver):
        cy = device.stats
        text = (
            f"{cy.samples} samples, {cy.decoder.lost_packets} packets lost, "
            f"{cy.decoder.resyncs} resyncs, {cy.reconnects} reconnects"
        )
        return text + (f"; {cy.last_error}" if cy.last_error else "")
    health = getattr(device, "health_text", None)
    return str(health()) if callable(health) else ""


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
            name = "ros2" if isinstance(device, Ros2Devices) else getattr(device, "name", "device")
            text = str(err).removeprefix(f"{name}: ").splitlines()[0] if str(err) else repr(err)
            raise UserError(f"{name}: {text}") from None
        opened.append(device)
