"""The turret's line of sight in the loop: modes ``joint``, ``point``, ``stabilise``, ``track``.

``joint`` is the axes' own behaviour (each holds or moves its joint angle on its encoder).
The others steer the LOS in inertial space through :class:`~turretd.control.los_loop.LosLoop`,
which needs an azimuth axis ``az`` and an elevation axis ``el`` of the cascade structure and
the ship's INS (``turret.ins``, read from the bus):

* ``stabilise``: hold the LOS the estimate has at the command;
* ``point``: slew both joints (their reference generators, time-optimal under the axes'
  limits) to the joint angles of an earth-frame bearing and elevation at the deck's attitude
  then, once there, hold that earth direction (``pointing`` → ``point``);
* ``track``: follow the target the video tracker reports (:mod:`turretd.control.target_track`),
  its rate and acceleration fed forward. The target estimator runs in every mode once the
  tracker is heard: each report is dated by its receipt less the loop's delay in taking it
  and less its own age, and rebuilt in earth with the controller's elevation frame of that
  time (a :class:`~turretd.control.target_track.LosHistory` pushed every cycle; turned onto
  the LOS estimate with ``los.track_frame = "estimate"``), as the offline runner does
  (:mod:`turretd.analysis.track_run`). So ``track`` is taken only with a confirmed track
  (the operator points the LOS at the target first, ``point`` or joint moves, and the tracker
  locks on); it follows ``TargetTrack.predict(now)`` through coasts and leaves for joint hold
  when the track is lost (``tracking.max_coast_s``, 1 s by default, without a used frame).
  The tracker counts as not heard after ``tracking.stale_after_s`` (0.5 s) without a report:
  the daemon is not told the tracker's frame rate; the default suits the 25-60 Hz of video
  trackers. The estimator's settings are the turret's ``[tracking]``.

Every cycle, in every mode, the LOS estimate runs (INS samples dated by their receipt time
less the configured latency; gyros and encoders of this cycle), so a mode starts from a
settled estimate. A mode is refused with the reason when an axis is not enabled, the INS is
not heard or stale, the direction is within ``los.zenith_margin_rad`` of the deck's zenith
or outside the elevation limits, or (track) there is no tracker or no track. Transitions are
bumpless: the rate loops' integrators go on; leaving a LOS mode (a command, a fault, a stale
INS, a lost track) holds each joint where it is. Nothing here does I/O; events and refusals
go to the daemon.
"""

from __future__ import annotations

import math

from drivers.protocol.tracker import TrackerStatus
from turretd.control.build import build_los_axis, build_los_loop
from turretd.control.frames import (
    angle_between,
    bearing_elevation,
    direction,
    joint_angles,
)
from turretd.control.los_estimate import frame_along
from turretd.control.los_loop import LosLoop
from turretd.control.target_track import LosHistory, Outcome, TargetTrack, TrackStatus, track_settings

from .lifecycle import ENABLED

JOINT, POINTING, POINT, STABILISE, TRACK = "joint", "pointing", "point", "stabilise", "track"
LOS_MODES = frozenset((POINT, STABILISE, TRACK))
POINT_ARRIVED_RAD = 0.02   # a point slew hands over to the LOS loop within this of its joints (without
                            # the rate feed-forward the joints' following lag made the slew 1.43x the
                            # time-optimal one at 0.002, 1.26x at 0.02; with it, point-offline: 1.09x)


class Sightline:
    def __init__(self, turret, axes_by_name: dict, period_s: float, event):
        self.turret, self.period_s, self.event = turret, period_s, event
        self.mode = JOINT
        self.az, self.el = axes_by_name.get("az"), axes_by_name.get("el")
        self.unavailable = self._why_unavailable()
        self.loop: LosLoop | None = None
        self.ins_cfg = turret.ins
        self.last_ins_rx: float | None = None
        self.ins_samples = 0
        self.target_v = None          # the earth direction of point / stabilise
        self.currents = None          # this cycle's (az, el) currents while a LOS mode drives
        self._observed = None         # this cycle's elevation frame and deck rates (observe)
        if self.unavailable is None:
            self.loop = build_los_loop(turret, self.az.config, self.el.config,
                                       (self.az.controller.rate_loop, self.el.controller.rate_loop), period_s)
        self.target = TargetTrack(track_settings(turret.tracking))   # the video tracker's target,
        # estimated in every mode
        self.tracker_stale_s = turret.tracking.stale_after_s
        self.history = LosHistory()   # the controller's elevation frame, for the reports' capture times
        self.on_estimate = turret.los.track_frame == "estimate"
        self.last_tracker_rx: float | None = None
        self.tracker_reports = 0
        self._tracker_failing = False
        self._t_status: float | None = None   # the loop's time of the last update (for status)

    def _why_unavailable(self) -> str | None:
        if self.az is None or self.el is None:
            return "the LOS modes need an azimuth axis 'az' and an elevation axis 'el'"
        if self.az.controller.rate_loop is None or self.el.controller.rate_loop is None:
            return "the LOS modes run on the axes' rate loops: both axes need the cascade structure"
        if self.turret.ins is None:
            return "the LOS modes need the ship's INS: the turret has no [ins] table"
        return None

    def _los_axis(self, ax):
        return build_los_axis(ax.config, self.turret.los, self.period_s, ax.controller.rate_loop)

    # -- every cycle ---------------------------------------------------------------------
    def ins(self, reading, t: float, now: float) -> None:
        """The INS link's latest reading (a new one once): into the LOS estimate, dated by
        its receipt less the configured latency, on the loop's time."""
        if self.loop is None or reading is None or reading.received_s == self.last_ins_rx:
            return
        self.last_ins_rx = reading.received_s
        self.ins_samples += 1
        captured = t - (now - reading.received_s) - self.ins_cfg.latency_s
        rates = None if reading.roll_rate_rad_s is None or reading.pitch_rate_rad_s is None \
            or reading.yaw_rate_rad_s is None else (reading.roll_rate_rad_s, reading.pitch_rate_rad_s,
                                                    reading.yaw_rate_rad_s)
        self.loop.ins(captured, reading.roll_rad, reading.pitch_rad, reading.yaw_rad, t,
                      self.az.pos, self.el.pos, rates)

    def ins_stale(self, now: float) -> bool:
        return self.last_ins_rx is None or now - self.last_ins_rx > self.ins_cfg.stale_after_s

    def observe(self, t: float, dt: float) -> None:
        if self.loop is not None and self.az.armed and self.el.armed:
            self._observed = self.loop.observe(t, self.az.pos, self.el.pos, self.az.rate, self.el.rate, dt)
            u = self.loop.estimator.u
            if u is not None:
                r = self._observed[0]
                self.history.push(t, frame_along(r, u) if self.on_estimate else r)
        else:
            self._observed = None

    def tracker(self, reports, t: float, now: float) -> None:
        """The tracker's reports since the last cycle, into the target estimator: captured at
        their receipt less their age, on the loop's time."""
        if self.loop is None:
            return
        if reports:
            self._tracker_failing = False
        for rep in reports:
            self.last_tracker_rx = rep.received_s
            self.tracker_reports += 1
            captured = t - (now - rep.received_s) - rep.age_s
            if rep.status is TrackerStatus.OK:
                self.target.measure(rep.frame, captured, rep.offset_h_rad, rep.offset_v_rad,
                                    self.history.at(captured))
            else:
                self.target.no_target(rep.frame, captured)

    def tracker_failed(self, why: str) -> None:
        """An error in the target estimator: the track is dropped (a new one starts from the
        next reports); track mode, and only it, is left for joint hold."""
        self.target = TargetTrack(self.target.settings)
        if self.mode == TRACK:
            self.leave(f"track left for joint hold: {why}")
        elif not self._tracker_failing:   # once, not every cycle it recurs
            self.event("mode", None, None, f"the track was dropped: {why}")
        self._tracker_failing = True

    def tracker_stale(self, now: float) -> bool:
        return self.last_tracker_rx is None or now - self.last_tracker_rx > self.tracker_stale_s

    def update(self, t: float, dt: float, now: float) -> None:
        """Before the axes' update: leave a LOS mode that can no longer run; a point slew that
        has arrived becomes a hold; in a LOS mode, this cycle's currents (``self.currents``)."""
        self.currents = None
        self._t_status = t
        if self.mode == JOINT:
            return
        why = self._cannot_run(now)
        if why is not None:
            self.leave(f"{self.mode} left for joint hold: {why}")
            return
        if self.mode == POINTING:
            if all(a.generator.done and abs(a.generator.position - a.pos) < POINT_ARRIVED_RAD
                   for a in (self.az, self.el)):
                self.loop.command(self.target_v)
                self.mode = POINT
                self.event("mode", None, None, "point: on the bearing, holding it in inertial space")
            return
        if self.mode == TRACK:
            est = self.target.predict(t)
            if est.status not in (TrackStatus.TRACKING, TrackStatus.COASTING):
                self.leave(f"track left for joint hold: the track is {est.status.value}")
                return
            self.target_v = est.direction
            # the same track, on: the position laws keep their state (reset only at engage)
            self.loop.command(est.direction, est.rate_rad_s, reset=False, accel=est.acceleration_rad_s2)
        if self._observed is None:
            return
        self.currents = self.loop.update(t, self.az.pos, self.el.pos, self.az.rate, self.el.rate, dt,
                                         self._observed)
        for a in (self.az, self.el):   # the joint reference follows: leaving is bumpless
            a.generator.hold(a.pos)

    def drives(self, ax) -> float | None:
        """This cycle's current for ``ax`` when the LOS loop drives it, else None."""
        c = self.currents
        if c is None:
            return None
        return c[0] if ax is self.az else c[1] if ax is self.el else None

    def _cannot_run(self, now: float) -> str | None:
        for a in (self.az, self.el):
            if a.lifecycle.state != ENABLED:
                return f"axis {a.name} is {a.lifecycle.state}"
        if self.mode != POINTING and self.ins_stale(now):
            return f"the INS is stale (nothing for over {self.ins_cfg.stale_after_s:g} s)"
        return None

    def leave(self, message: str) -> None:
        for a in (self.az, self.el):
            if a is not None and a.lifecycle.state == ENABLED:
                a.generator.hold(a.pos)
                # the joint laws take over from where the axis is: their error, feedback filter
                # and delayed references are of before the LOS mode (the rate loop's integral,
                # the torque that holds the axis, goes on)
                a.controller.resume()
        self.mode = JOINT
        self.currents = None
        self.event("mode", None, None, message)

    # -- commands --------------------------------------------------------------------------
    def _refusal(self, now: float) -> str | None:
        if self.unavailable is not None:
            return self.unavailable
        for a in (self.az, self.el):
            if a.lifecycle.state != ENABLED:
                return f"axis {a.name} is {a.lifecycle.state}: enable both axes first"
            if a.stepping:
                return f"axis {a.name} runs a step test"
        if self.ins_stale(now) or not self.loop.ready:
            return "the INS is not heard (stale or not yet received): no attitude to stabilise on"
        return None

    def _direction_refusal(self, v, t: float) -> str | None:
        att = self.loop.deck.at(t)
        _, el = joint_angles(v, *att)
        lim = self.el.config.limits
        margin = self.turret.los.zenith_margin_rad
        if el > math.pi / 2 - margin:
            return (f"the direction is {math.degrees(math.pi / 2 - el):.1f}° from the deck's zenith, inside "
                    f"the {math.degrees(margin):.1f}° zone where the azimuth cannot hold the LOS")
        if lim.position_min_rad is not None and el < lim.position_min_rad:
            return f"elevation {el:.3f} rad on the deck is below the axis's limit {lim.position_min_rad:g} rad"
        if lim.position_max_rad is not None and el > lim.position_max_rad:
            return f"elevation {el:.3f} rad on the deck is above the axis's limit {lim.position_max_rad:g} rad"
        return None

    def stabilise(self, t: float, now: float) -> str | None:
        why = self._refusal(now)
        if why is None:
            why = self._direction_refusal(self.loop.estimator.u, t)
        if why is not None:
            return why
        self._engage()
        self.target_v = self.loop.estimator.u
        self.loop.command(self.target_v)
        self.mode = STABILISE
        b, e = bearing_elevation(self.target_v)
        self.event("mode", None, None, f"stabilise: holding bearing {math.degrees(b) % 360:.3f}°, "
                                       f"elevation {math.degrees(e):.3f}°")
        return None

    def point(self, bearing: float, elevation: float, t: float, now: float) -> str | None:
        why = self._refusal(now)
        v = direction(bearing, elevation)
        if why is None:
            why = self._direction_refusal(v, t)
        if why is not None:
            return why
        self._engage()
        az, el = joint_angles(v, *self.loop.deck.at(t))
        if self.az.config.limits.continuous:   # the short way round
            az = self.az.pos + math.remainder(az - self.az.pos, 2 * math.pi)
        self.target_v = v
        self.az.generator.move_to(az)
        self.el.generator.move_to(el)
        self.mode = POINTING
        self.event("mode", None, None, f"point: slewing to bearing {math.degrees(bearing) % 360:.3f}°, "
                                       f"elevation {math.degrees(elevation):.3f}°")
        return None

    def track(self, t: float, now: float) -> str | None:
        why = self._refusal(now)
        if why is not None:
            return why
        if self.last_tracker_rx is None:
            return "no video tracker heard on this turret's bus: nothing to track"
        if self.tracker_stale(now):
            return f"the video tracker is stale (nothing for over {self.tracker_stale_s:g} s)"
        est = self.target.predict(t)
        if est.status is not TrackStatus.TRACKING:
            return (f"no confirmed track (the track is {est.status.value}): point the line of sight "
                    f"at the target until the tracker holds it")
        why = self._direction_refusal(est.direction, t)
        if why is not None:
            return why
        self._engage()
        self.target_v = est.direction
        self.loop.command(est.direction, est.rate_rad_s, reset=True, accel=est.acceleration_rad_s2)
        self.mode = TRACK
        b, e = bearing_elevation(est.direction)
        self.event("mode", None, None, f"track: following the target at bearing {math.degrees(b) % 360:.3f}°, "
                                       f"elevation {math.degrees(e):.3f}°")
        return None

    def joint(self) -> None:
        if self.mode != JOINT:
            self.leave("joint: the axes hold their joint angles")

    def _engage(self) -> None:
        """The LOS laws built afresh on the axes' rate loops of now (a gains command may have
        replaced a controller)."""
        self.loop.az, self.loop.el = self._los_axis(self.az), self._los_axis(self.el)

    def status(self) -> dict:
        out = {"mode": self.mode, "available": self.unavailable is None}
        if self.unavailable is not None:
            out["why_not"] = self.unavailable
            return out
        est = self.loop.estimator
        out["ins_samples"] = self.ins_samples
        if est.u is not None:
            b, e = bearing_elevation(est.u)
            out["los_bearing_rad"], out["los_elevation_rad"] = b, e
            out["gyro_bias_rad_s"] = {"az": est.bias_az, "el": est.bias_el}
        if self.mode in LOS_MODES or self.mode == POINTING:
            b, e = bearing_elevation(self.target_v)
            out["command_bearing_rad"], out["command_elevation_rad"] = b, e
            out["los_error_rad"] = {"elevation": self.loop.error[0], "cross_elevation": self.loop.error[1]}
            if est.u is not None:
                out["los_error_total_rad"] = angle_between(est.u, self.target_v)
        if self.last_tracker_rx is not None:
            c = self.target.counts
            out["track"] = {"state": self.target.status(self._t_status).value if self._t_status is not None
                            else "lost", "reports": self.tracker_reports,
                            "frames_used": c[Outcome.USED] + c[Outcome.STARTED], "frames_gated": c[Outcome.GATED],
                            "tracks_started": self.target.tracks_started, "tracks_lost": self.target.tracks_lost}
        return out
