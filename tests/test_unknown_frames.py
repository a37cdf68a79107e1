"""Frames on identifiers the daemon does not know are counted and reported: in the status
reply under ``loop.unknown_frames`` and in the run's result."""

from drivers.protocol import catalogue
from turretd.config import load_turret
from turretd.config.schema import HilConfig, LoopConfig, SimConfig
from turretd.harness.cosim import CoSim


def test_unknown_frames_are_counted_in_status_and_result():
    cs = CoSim(HilConfig(turret=load_turret("geared-50kg"), loop=LoopConfig(), sim=SimConfig(hub=None)))
    for _ in range(200):   # device readings, feedback and heartbeats: all known
        cs.step()
    assert cs.daemon.status()["loop"]["unknown_frames"] == 0
    ids = (0x123, 0x7F0, 0x7FF)
    assert not set(ids) & set(catalogue().by_id)
    for frame_id in ids:
        cs._sim_end.send(frame_id, bytes(8))
    cs._sim_end.send(0x7F0, b"\x01")
    cs.step()
    st = cs.daemon.status()
    assert st["loop"]["unknown_frames"] == 4
    assert st["axes"]["az"]["state"] == "idle" and st["axes"]["az"]["fault"] is None
    assert cs.daemon.result()["unknown_frames"] == 4
