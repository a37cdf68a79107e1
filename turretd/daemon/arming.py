"""Start-up that cannot race: a device stream is judged only once the loop has armed it.

Before the loop's first cycle the reader may have queued frames for a long time (cold
imports, the simulator compiling its physics, a busy machine): their CRC errors, counter
gaps and late frames say nothing about the link now. So each stream is *armed* by the loop
itself: at its first look the stream's counters are taken as a baseline (what came before
is counted apart, in ``before``), and from then on the stream must deliver a run of
``need`` good frames in a row (no CRC, length, counter-gap, late or implausible frame in
between) before its watchdogs start. An axis leaves ``starting`` once all three of its
streams (encoder, gyro, driver feedback) are armed. A stream that does not get there within
the start-up timeout fails the start-up with a message that names it, its frame count and
what was wrong: not a latched link fault.

Pure bookkeeping over the :class:`drivers.devices.LinkHealth` counters; no clock.
"""

from __future__ import annotations

ERROR_KINDS = ("crc_errors", "length_errors", "counter_gaps", "late", "implausible")


def error_total(health) -> int:
    """Every error a stream's counters hold (what its link-error bucket is fed): a gap in the
    counters counts once, however many frames it lost (a stall that loses 37 frames at once
    is one event, and a silence is the staleness check's to judge)."""
    return (health.crc_errors + health.length_errors + getattr(health, "gap_events", health.counter_gaps)
            + health.late + getattr(health, "implausible", 0))


class StreamArming:
    """One stream's way from the loop's first look to armed."""

    __slots__ = ("name", "need", "armed", "before", "_frames", "_errors", "_seen", "run", "frames",
                 "errors", "last_problem")

    def __init__(self, name: str, need: int):
        self.name = name
        self.need = max(1, int(need))
        self.armed = False
        self.before: dict | None = None   # the counters at the first look: counted apart
        self.run = 0                      # good frames in a row since the last error
        self.frames = 0                   # frames since the first look
        self.errors: dict[str, int] = {k: 0 for k in ERROR_KINDS}   # since the first look
        self.last_problem = ""

    def observe(self, health) -> bool:
        """One look per cycle; True once armed."""
        snap = {k: getattr(health, k, 0) for k in ERROR_KINDS}
        frames = health.frames - getattr(health, "repeats", 0)   # a repeated frame is no new one
        if self.before is None:
            self.before = {"frames": frames, **snap}
            self._frames, self._errors = frames, snap
            return False
        new_frames = frames - self._frames
        bad = {k: snap[k] - self._errors[k] for k in ERROR_KINDS if snap[k] != self._errors[k]}
        self._frames, self._errors = frames, snap
        self.frames += new_frames
        if bad:
            for k, v in bad.items():
                self.errors[k] += v
            self.run = 0
            self.last_problem = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in bad.items())
        else:
            self.run += new_frames
        if self.run >= self.need:
            self.armed = True
        return self.armed

    def describe(self) -> str:
        """Why this stream is not armed (for the start-up failure)."""
        if self.before is None:
            return f"{self.name}: never looked at"
        errs = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in self.errors.items() if v)
        before = sum(v for k, v in self.before.items() if k != "frames")
        return (f"{self.name}: {self.frames} frames since the loop armed it, {self.run} good in a row "
                f"(needs {self.need})" + (f"; errors since then: {errs}" if errs else
                                          ("; no frame at all" if not self.frames else ""))
                + (f"; before arming (not judged): {self.before['frames']} frames, {before} errors"
                   if self.before["frames"] else ""))
