"""What the loop keeps per axis (:class:`AxisRuntime`), per cycle (:class:`Trace`), and the
port used without a telemetry process (:class:`NullPort`)."""

from __future__ import annotations

from array import array
from dataclasses import dataclass, field

from drivers.devices import AxisDevices
from drivers.protocol import DriveMode
from turretd.config.schema import AxisConfig, HilConfig
from turretd.control.build import ControllerChoice, build_axis_controller, rate_limit_rad_s, reference_generator
from turretd.control.settle import SettleWatch
from turretd.control.stop_ramp import StopRamp
from turretd.control.trajectory import ReferenceGenerator

from .arming import StreamArming
from .guards import AxisGuard, ReadingGuard, stale_cycles
from .lifecycle import Lifecycle
from .watchdogs import EncoderRate, LinkWatch, RateCrossCheck, Staleness

ENC_RATE_TAU_S = 0.005  # time constant of the encoder's differentiated rate (a controlled stop's
                        # feedback when the gyro is lost)
STAGES = ("drain", "read", "checks", "control", "encode", "send", "boundary", "total")


class SensorChannel:
    """One sensor stream of an axis: its link, its plausibility guard, its staleness."""

    __slots__ = ("name", "link", "guard", "watch")

    def __init__(self, name: str, link, guard: ReadingGuard, watch: Staleness):
        self.name, self.link, self.guard, self.watch = name, link, guard, watch


@dataclass(eq=False, slots=True)
class AxisRuntime:
    """Everything the loop holds for one axis. ``pos``, ``rate`` (the read stage's output),
    ``ref`` and ``u`` (the update stage's) are this cycle's values, overwritten each cycle."""

    name: str
    index: int
    config: AxisConfig
    devices: AxisDevices
    controller: object
    mode: DriveMode               # the drive mode while the output is on
    generator: ReferenceGenerator
    choice: ControllerChoice
    guard: AxisGuard
    encoder: SensorChannel
    gyro: SensorChannel
    feedback: Staleness           # driver feedback: staleness, by its timestamp
    links: LinkWatch
    cross: RateCrossCheck
    enc_rate: EncoderRate
    arming: tuple                 # StreamArming of encoder, gyro, feedback (start-up)
    lifecycle: Lifecycle = field(default_factory=Lifecycle)
    stepping: bool = False
    excite: object | None = None  # the identification excitation running (turretd.daemon.exciting.ExciteRun)
    armed: bool = False           # its streams are judged (turretd.daemon.arming)
    position: float = 0.0         # the encoder's reading, unwrapped on a continuous axis
    enc_pred: float = 0.0         # the gyro's angle since the last accepted encoder reading [rad]
    still_cycles: int = 0         # cycles in a row with the encoder's rate below standstill
    stop: StopRamp | None = None  # the controlled stop in progress (state stopping)
    stop_sensor: str = "gyro"     # the sensor it runs on
    pos: float = 0.0
    rate: float = 0.0
    ref: float = 0.0
    u: float = 0.0
    frame: bytes = b""            # this cycle's command frame
    settle: SettleWatch | None = None   # inside the settle band for the dwell (the update stage)

    @property
    def enabled(self) -> bool:
        return self.lifecycle.output_on

    @property
    def fault(self) -> str | None:
        f = self.lifecycle.fault
        return f.reason if f else None

    @property
    def rate_limit(self) -> float:
        return self.config.limits.rate_max_rad_s or rate_limit_rad_s(self.config)

    @property
    def enc_guard(self) -> ReadingGuard:
        return self.encoder.guard

    @property
    def gyro_guard(self) -> ReadingGuard:
        return self.gyro.guard

    def channel(self, sensor: str) -> SensorChannel:
        return self.encoder if sensor == "encoder" else self.gyro

    @property
    def healths(self) -> tuple:
        d = self.devices
        return d.encoder.health, d.gyro.health, d.feedback.health


def build_axis(k: int, name: str, axis_cfg: AxisConfig, transport, cfg: HilConfig, period_s: float) -> AxisRuntime:
    """Axis ``k``'s devices on ``transport``, its controller, guards and watchdogs."""
    lp = cfg.loop
    dev = AxisDevices(transport, k)
    choice = ControllerChoice()
    ctl = build_axis_controller(axis_cfg, period_s, choice)
    mode = DriveMode.for_command_kind(ctl.command_kind)
    lim = axis_cfg.limits
    rate_limit = lim.rate_max_rad_s or rate_limit_rad_s(axis_cfg)
    guard = AxisGuard(axis_cfg, rate_limit, mode == DriveMode.CURRENT)
    dev_p = cfg.turret.period_s   # the sensors sample once per device tick
    stale = stale_cycles(lp.stale_after_s, lp)
    enc = SensorChannel("encoder", dev.encoder,
                        ReadingGuard(guard.overspeed * dev_p, lp.encoder_jump_margin_rad, lim.continuous,
                                     dev_p, lp.resync_frames), Staleness(stale))
    gyro = SensorChannel("gyro", dev.gyro,
                         ReadingGuard(lp.gyro_jump_accel_ratio * lim.accel_max_rad_s2 * dev_p,
                                      lp.gyro_jump_margin_rad_s, False, dev_p, lp.resync_frames), Staleness(stale))
    return AxisRuntime(
        name, k, axis_cfg, dev, ctl, mode, reference_generator(axis_cfg, inertia_source=ctl.adaptation), choice,
        guard, enc, gyro, Staleness(stale_cycles(lp.feedback_stale_after_s, lp)),
        LinkWatch(lp.link_errors_max, lp.link_errors_window_s),
        RateCrossCheck(dev_p, lp.rate_check_window_s, lp.rate_mismatch_max_rad_s), EncoderRate(ENC_RATE_TAU_S),
        tuple(StreamArming(f"{name} {kind}", lp.startup_good_frames) for kind in ("encoder", "gyro", "driver feedback")),
        settle=SettleWatch(lim.settle_band_rad, lim.settle_dwell_s))


@dataclass
class Trace:
    """Per-cycle record for the run's result, preallocated for ``capacity`` cycles."""

    capacity: int
    axes: list[str]
    n: int = 0
    t: array = field(init=False)
    lateness_ns: array = field(init=False)
    stage_ns: dict = field(init=False)
    signals: dict = field(init=False)

    def __post_init__(self):
        z = bytes(8 * self.capacity)
        self.t = array("d", z)
        self.lateness_ns = array("q", z)
        self.stage_ns = {s: array("q", z) for s in STAGES}
        self.signals = {a: {k: array("d", z) for k in ("reference", "position", "rate", "command", "kp")}
                        for a in self.axes}


class NullPort:
    """No command API, no telemetry (offline tools, tests)."""

    lost = False
    answers_status = False   # True: the port answers status and faults from snapshots (status())

    def poll_all(self) -> list:
        """The commands to apply at this cycle boundary: every safety command waiting
        (estop, disable, stop) first, then at most one other."""
        return []

    def reply(self, req_id, reply: dict) -> None:
        pass

    def event(self, event: dict) -> None:
        pass

    def state_due(self) -> bool:
        return False

    def status(self, snapshot: dict) -> None:
        pass

    def push_state(self, values) -> None:
        pass

    def push_frame(self, t, direction, frame_id, data) -> None:
        pass
