"""Shutdown: every enabled axis decelerates to rest before the drivers are disabled."""

from __future__ import annotations

from drivers.protocol import HostState
from turretd.control.trajectory import HOLD

from .lifecycle import ENABLED, STOPPING

REST_TIMEOUT_S = 3.0    # at most this long to bring the axes to rest
REST_STILL_CYCLES = 20  # an axis is at rest once its encoder's rate stayed below standstill this long


def begin(d) -> float:
    """Every enabled axis decelerates to rest (a step in progress from where the axis is);
    returns how long it may take [s of loop time]."""
    for ax in d.axes:
        if ax.excite is not None:   # its gains back, then the same deceleration
            d.excitations.end(ax, d.t_now, "the daemon is stopping")
        if ax.lifecycle.state == ENABLED:
            if ax.stepping:   # decelerate from where the axis is, not from the step's end
                ax.generator.rebase(ax.position, ax.gyro.guard.last)
            ax.stepping = False
            ax.generator.stop()
    d.host.heartbeat(HostState.STOPPING)
    return REST_TIMEOUT_S


def at_rest(d) -> bool:
    """Every enabled axis's reference stopped and the axis itself still (its encoder's rate
    below standstill for REST_STILL_CYCLES), no controlled stop in progress."""
    return all(ax.lifecycle.state != STOPPING and (ax.lifecycle.state != ENABLED or (
        ax.generator.mode == HOLD and ax.still_cycles >= REST_STILL_CYCLES)) for ax in d.axes)
