"""Switching axes on and off: enable (hold where it is), disable (output off, brake on), and
the same for every axis at a profile's start and at shutdown."""

from __future__ import annotations

from drivers.protocol import DriveMode

from .lifecycle import ENABLED, STOPPING


def enable(d, ax) -> str | None:
    """Power the axis's driver and hold where it is; the refusal, if its state forbids."""
    refusal = ax.lifecycle.enable()
    if refusal:
        return refusal
    ax.generator.hold(ax.position)
    ax.guard.reset()
    ax.controller.reset()
    d.event("state", ax.name, None, "enabled")
    return None


def disable(d, ax) -> None:
    """Output off, brake on; a controlled stop in progress is cut, an excitation ended (its
    rate loop's gains back at once: a command at the same boundary finds them)."""
    was = ax.lifecycle.state
    ax.lifecycle.disable()
    if ax.excite is not None:
        d.excitations.end(ax, d.t_now, "disabled")
    ax.stepping = False
    if was == ENABLED:
        d.event("state", ax.name, None, "disabled")
    elif was == STOPPING:   # a disable cuts a controlled stop: output off at once
        d.controlled_stops.end(ax, "cut by disable", d.t_now)


def enable_all(d) -> None:
    """Enable every idle axis (the profile's start); the driver hears a live host first."""
    d.restart_heartbeat()
    for ax in d.axes:
        enable(d, ax)
    d.profile.start({ax.name: ax.generator.position for ax in d.axes})


def disable_all(d) -> None:
    """Every axis off, the OFF frame sent three times."""
    for ax in d.axes:   # a controlled stop still running at the end is cut (recorded so)
        if ax.lifecycle.state == STOPPING:
            d.controlled_stops.end(ax, "cut at shutdown", d.t_now)
    for _ in range(3):  # more than once: a single lost frame must not leave a motor driven
        for ax in d.axes:
            disable(d, ax)
            ax.devices.command.send(DriveMode.OFF, False, 0.0)
