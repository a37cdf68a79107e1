"""The simulated driver's watchdog takes a host heartbeat only with a good CRC and length,
as a real driver does; a bad one is ignored and counted."""

import math

from drivers.protocol import catalogue
from drivers.transports.memory import memory_pair
from plantsim.devices import SimulatedTurret
from turretd.config import load_turret
from turretd.config.schema import SimConfig


def _sim():
    ours, _ = memory_pair()
    return SimulatedTurret(load_turret("geared-50kg"), SimConfig(hub=None), ours, lockstep=False, clock=lambda: 0.0)


def test_a_heartbeat_with_a_bad_crc_or_length_does_not_feed_the_watchdog():
    sim = _sim()
    hb = catalogue()["HOST_HEARTBEAT"]
    good = hb.pack((1,), 0)
    assert sim.last_host_s == -math.inf
    sim.on_frame(1.0, hb.frame_id, good)
    assert sim.last_host_s == 1.0 and sim.stats.bad_heartbeats == 0
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0x5A
    bad_payload = bytearray(good)
    bad_payload[0] ^= 0x01      # the payload changed under its CRC
    for t, data in ((2.0, bytes(bad_crc)), (3.0, bytes(bad_payload)), (4.0, good[:-1]), (5.0, b"")):
        sim.on_frame(t, hb.frame_id, data)
    assert sim.last_host_s == 1.0, "a bad heartbeat fed the watchdog"
    assert sim.stats.bad_heartbeats == 4 and sim.stats.unknown_frames == 0
    sim.on_frame(6.0, hb.frame_id, hb.pack((1,), 1))
    assert sim.last_host_s == 6.0 and sim.stats.bad_heartbeats == 4


def test_only_bad_heartbeats_do_not_start_the_fault_clock():
    sim = _sim()
    hb = catalogue()["HOST_HEARTBEAT"]
    data = bytearray(hb.pack((1,), 0))
    data[-1] ^= 0xFF
    sim.on_frame(1.0, hb.frame_id, bytes(data))
    assert sim._host_tick0 is None and sim.stats.bad_heartbeats == 1


def test_the_daemons_heartbeats_are_all_accepted():
    from turretd.config.schema import HilConfig, LoopConfig
    from turretd.harness.cosim import CoSim
    cs = CoSim(HilConfig(turret=load_turret("geared-50kg"), loop=LoopConfig(), sim=SimConfig(hub=None)))
    cs.run(1.0)
    assert cs.sim.stats.bad_heartbeats == 0
    assert cs.t - cs.sim.last_host_s < 0.15 and [d.trips for d in cs.sim.stats.drivers] == [0, 0]
