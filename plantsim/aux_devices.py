"""The turret's devices that belong to no axis, as the simulator plays them on the bus: the
ship's INS (:mod:`plantsim.ins`, NMEA 2000 frames) and the video tracker on the elevation
frame (:mod:`plantsim.tracker`, ``TRACKER_TRACK`` frames, looking at a target of
:mod:`plantsim.targets`).

Both are off unless configured: the INS with ``sim.ins`` (it needs the turret's ``[ins]``),
the tracker with ``sim.target`` other than ``none`` (``sim.tracker`` its settings). Each
plant tick :meth:`AuxDevices.frames` is called once, after the physics advanced, with the
plant at that tick: the INS takes the deck's true attitude every tick (its own schedule
decides when a sample goes out); the tracker the elevation frame's true orientation
``deck_to_earth(roll, pitch, yaw)·Rz(az)·Ry(el)`` and the target's true direction, but only
on the ticks a camera frame is exposed (about 30 a second), so the ticks in between cost a
deque append and two comparisons. No numpy per tick: the INS draws its noise in chunks,
the tracker draws one uniform and two normals per camera frame.

Random streams (assumption: independent of the plant's, deterministic for the turret's
seed): the INS's is child 7 of ``SeedSequence(seed)``, as in the offline LOS run
(:func:`turretd.analysis.los_run.run_los`), so a seed gives the same INS errors there and
here; the tracker's is child 100 (beyond the plant's 2·axes + 1).

Injected faults reach them through :class:`plantsim.faults.FaultInjector` as devices
``"ins"`` and ``"tracker"`` (a ``stuck`` fault here, on the values; the frame faults when
the simulator sends the frames).
"""

from __future__ import annotations

import numpy as np

from drivers.protocol import nmea2000
from drivers.protocol.tracker import TRACKER_TRACK_ID
from turretd.config.schema import SimConfig, TurretConfig
from turretd.control.frames import deck_to_earth, matmul, rot_y, rot_z

from .faults import FaultInjector
from .ins import SimulatedIns, ins_frames, ins_sentence
from .targets import PathTarget, crossing, weave
from .tracker import SimulatedTracker, TrackerConfig

INS_SOURCE_ADDRESS = nmea2000.DEFAULT_SOURCE   # the INS's claimed address (assumption: 0x50)
TARGETS = {"crossing": crossing, "weave": weave}
_INS_SEED_CHILD = 7
_TRACKER_SEED_CHILD = 100


class AuxDevices:
    """The INS and the tracker of one simulated turret (either or both may be absent)."""

    def __init__(self, turret: TurretConfig, sim: SimConfig, faults: FaultInjector, nmea0183: bool = False):
        """``nmea0183``: the INS speaks NMEA 0183 ($PASHR lines, on its serial line), not NMEA 2000."""
        self.faults = faults
        self.nmea0183 = nmea0183
        self.ins: SimulatedIns | None = None
        self.tracker: SimulatedTracker | None = None
        self.target: PathTarget | None = None
        self.ins_samples = self.tracker_reports = 0
        if sim.ins:
            if turret.ins is None:
                raise ValueError(f"sim.ins: turret {turret.name!r} has no [ins] table")
            rng = np.random.default_rng(np.random.SeedSequence(turret.seed).spawn(_INS_SEED_CHILD + 1)[-1])
            self.ins = SimulatedIns(turret.ins, turret.period_s, rng)
            self.ins_cfg = turret.ins
        if sim.target != "none":
            self.target = TARGETS[sim.target](turret.ship)
            rng = np.random.default_rng(np.random.SeedSequence(turret.seed, spawn_key=(_TRACKER_SEED_CHILD,)))
            self.tracker = SimulatedTracker(TrackerConfig.from_sim(sim.tracker), turret.period_s, rng)

    @property
    def active(self) -> bool:
        return self.ins is not None or self.tracker is not None

    def frames(self, t: float, plant) -> list[tuple[str, int, bytes]]:
        """``(device, frame_id, data)`` of what the INS and the tracker send at this tick (at
        time ``t``, the plant's), in that order; usually none."""
        out = []
        ins = self.ins
        if ins is not None:
            sample = ins.update(t, *plant.attitude)
            if sample is not None:
                self.ins_samples += 1
                if self.faults.active:
                    sample = self.faults.ins_sample(sample)
                if self.nmea0183:
                    out.append(("ins", 0, ins_sentence(sample, self.ins_cfg)))
                else:
                    for frame_id, data in ins_frames(sample, INS_SOURCE_ADDRESS):
                        out.append(("ins", frame_id, data))
        tracker = self.tracker
        if tracker is not None:
            r_el = target = None
            if tracker.due(t):
                az, el = plant.joint_angles()
                r_el = matmul(matmul(deck_to_earth(*plant.attitude), rot_z(az)), rot_y(el))
                target = self.target.direction(t).unit
            for report in tracker.tick(t, r_el, target):
                self.tracker_reports += 1
                if self.faults.active:
                    report = self.faults.tracker_report(report)
                out.append(("tracker", TRACKER_TRACK_ID, report.payload()))
        return out
