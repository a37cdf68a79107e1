"""The consoles attached to a turret, and when the turret has lost them (issue 13).

A console that attaches (``turretd console``) puts a heartbeat on
``turret/<name>/console/<id>`` every :data:`BEAT_S` and a ``delete`` there when it leaves. The
daemon's telemetry process subscribes to them. Heartbeats, not Zenoh liveliness tokens: a
router whose link to another host dies silently while it still has samples to send there
keeps that host's tokens until the link returns (measured here: a 40 s cut, the token never
withdrawn), so a token cannot say that the console is gone; a heartbeat that stops does.

:class:`ConsoleWatch` is the pure part: fed the beats and leaves with their times, it says
once when no console has been heard for ``lost_after_s`` after one was (the daemon then
takes the configured safe action), and re-arms when one beats again. Short-lived CLI calls
attach nothing: a turret nobody attached to never takes the action.
"""

from __future__ import annotations

import math

BEAT_S = 0.1          # a console's heartbeat period
ATTACHED_S = 0.5      # a console counts as attached while heard this recently


class ConsoleWatch:
    def __init__(self, lost_after_s: float | None, action: str):
        self.lost_after_s, self.action = lost_after_s, action
        self.heard: dict[str, float] = {}   # console → its last beat
        self.armed = False                  # a console has beaten since the last action
        self.last_heard = math.nan          # the last beat or leave of any console
        self.actions = 0                    # safe actions taken
        self.last_lost_s = math.nan         # how long they had been gone at the last action
        self.last_reply: dict | None = None   # the loop's reply to the last action

    def beat(self, console: str, now: float) -> None:
        self.heard[console] = now
        self.armed, self.last_heard = True, now

    def leave(self, console: str, now: float) -> None:
        if self.heard.pop(console, None) is not None:
            self.last_heard = now

    def attached(self, now: float) -> int:
        return sum(1 for t in self.heard.values() if now - t <= ATTACHED_S)

    def due(self, now: float) -> float | None:
        """How long no console has been heard, once, when that passes ``lost_after_s`` with
        none attached (then disarmed until one beats again); else None."""
        if self.lost_after_s is None or not self.armed or self.attached(now):
            return None
        gone = now - self.last_heard
        if gone < self.lost_after_s:
            return None
        self.armed = False
        self.actions += 1
        self.last_lost_s = gone
        self.heard.clear()
        return gone

    def status(self, now: float) -> dict:
        n = self.attached(now)
        gone = None if n or math.isnan(self.last_heard) else round(now - self.last_heard, 3)
        return {"attached": n, "lost_after_s": self.lost_after_s, "action": self.action,
                "unheard_for_s": gone, "armed": self.armed, "actions_taken": self.actions,
                "last_action": self.last_reply}
