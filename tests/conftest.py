import pytest

from turretd.config import load_turret


@pytest.fixture(scope="session")
def paper_bare():
    return load_turret("paper-bare")


@pytest.fixture(scope="session")
def geared():
    return load_turret("geared-50kg")


class _Sink:
    """A bus that takes every frame and delivers none: the daemon without a simulator."""
    name = "sink"

    def __init__(self):
        from drivers.transports.base import TransportStats
        self.stats = TransportStats()

    def send(self, frame_id, data):
        return True

    def start(self, cb):
        pass

    def close(self):
        pass


@pytest.fixture()
def daemon(geared):
    """The loop's daemon on the geared turret, both axes' sensors heard once, armed: for the
    loop's answers to commands without a bus or a clock."""
    from drivers.protocol import catalogue
    from turretd.config.schema import BusConfig, HilConfig, LoopConfig, SimConfig
    from turretd.daemon.loop import Daemon
    cfg = HilConfig(turret=geared, bus=BusConfig(interface="virtual", channel="x"), loop=LoopConfig(),
                    sim=SimConfig(hub=None))
    d = Daemon(cfg, _Sink())
    for k, ax in enumerate(d.axes):
        ax.devices.encoder.on_frame(0.0, catalogue().for_axis("ENC_POS", k).pack((0.0, 0), 0))
        ax.devices.gyro.on_frame(0.0, catalogue().for_axis("GYRO_RATE", k).pack((0.0, 0), 0))
    d.arm_now()
    return d
