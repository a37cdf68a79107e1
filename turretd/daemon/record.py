"""The loop's per-cycle state record: its layout, defined here only, and its values.

One flat tuple of floats per cycle: :data:`CYCLE_FIELDS`, then :data:`AXIS_FIELDS` per axis,
with the state and the reference mode as codes (indices into :data:`~turretd.daemon.lifecycle.STATES`
and :data:`MODES`). :mod:`turretd.telemetry.records` reads it back by the same names.
"""

from __future__ import annotations

import struct

from .lifecycle import STATE_CODES

MODES = ("hold", "move", "jog", "step", "excite")    # codes in telemetry: keep the order
MODE_CODES = {m: k for k, m in enumerate(MODES)}
CYCLE_FIELDS = ("t_s", "cycle", "lateness_us", "compute_us", "missed_cycles")
AXIS_FIELDS = ("state", "mode", "reference_rad", "reference_rate_rad_s", "position_rad", "rate_rad_s",
               "error_rad", "prediction_rad", "kp", "law_output", "command", "current_a")


def state_struct(n_axes: int) -> struct.Struct:
    return struct.Struct("<" + "d" * (len(CYCLE_FIELDS) + n_axes * len(AXIS_FIELDS)))


def mode_of(ax) -> str:
    """What drives the axis's reference: an excitation, a step test, or its generator's mode."""
    return "excite" if ax.excite is not None else "step" if ax.stepping else ax.generator.mode


def state_values(t: float, cycles: int, lateness_ns: int, compute_ns: int, missed: int, axes) -> list:
    """One record, in the layout above, from the axes' values of this cycle."""
    values = [t, float(cycles), lateness_ns / 1e3, compute_ns / 1e3, float(missed)]
    for ax in axes:
        gen = ax.generator
        ctl = ax.controller
        law = ctl.law
        fb = ax.devices.feedback.latest
        run = ax.excite
        values += (STATE_CODES[ax.lifecycle.state], MODE_CODES[mode_of(ax)], ax.ref,
                   run.plan.rate_ref if run is not None else gen.rate, ax.pos, ax.rate, ax.ref - ax.pos, getattr(law, "prediction", 0.0), law.kp,
                   ctl.position_output, ax.u, fb.current_a if fb else 0.0)
    return values
