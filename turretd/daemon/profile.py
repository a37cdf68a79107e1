"""Scripted motion profiles: the reference of each axis as a function of profile time."""

from __future__ import annotations

from turretd.config.schema import ProfileConfig


class StepProfile:
    """References that step to ``position_rad`` at ``t_s``; before its first move an axis
    holds the position it had when the profile started."""

    def __init__(self, cfg: ProfileConfig, axes: list[str]):
        self.duration_s = cfg.duration_s
        self.moves = {a: sorted(((m.t_s, m.position_rad) for m in cfg.moves if m.axis == a)) for a in axes}
        self._next = {a: 0 for a in axes}
        self.reference = {a: 0.0 for a in axes}

    def start(self, positions: dict[str, float]) -> None:
        self.reference = dict(positions)
        self._next = {a: 0 for a in self.moves}

    def due(self, axis: str, t: float) -> float | None:
        """The target of a move of ``axis`` that falls due at ``t`` (once), else None."""
        moves = self.moves[axis]
        i = self._next[axis]
        target = None
        while i < len(moves) and moves[i][0] <= t:
            target = moves[i][1]
            i += 1
        self._next[axis] = i
        if target is not None:
            self.reference[axis] = target
        return target
