"""Click parameter types and option groups shared by every command that needs them."""

from __future__ import annotations

import functools

import click

from ..config.load import available_presets
from ..control.build import CONTROLLERS
from ..errors import UnitError
from ..units import parse_angle, parse_duration


class _UnitType(click.ParamType):
    def __init__(self, name: str, parse):
        self.name = name
        self._parse = parse

    def convert(self, value, param, ctx):
        if isinstance(value, float):
            return value
        try:
            return self._parse(value)
        except UnitError as err:
            self.fail(str(err), param, ctx)


ANGLE = _UnitType("angle", parse_angle)
DURATION = _UnitType("duration", parse_duration)


def controller_options(f):
    """--turret/--axis/--motor/--structure/--controller/gains/timing/limits/noise options."""
    opts = [
        click.option("--turret", "turret", default="paper-bare", show_default=True,
                     help=f"turret preset ({', '.join(available_presets('turrets'))}) or a TOML file"),
        click.option("--axis", "axis", default=None,
                     help="axis to step (a name from the turret, or 'all'); default: the first"),
        click.option("--motor", type=click.Choice(available_presets("motors") or ["A", "B", "C"]),
                     default=None, help="replace every axis's motor with this preset"),
        click.option("--structure", type=click.Choice(["paper", "cascade"]), default=None,
                     help="paper: position law output = armature voltage; cascade: rate command "
                          "to a gyro PI rate loop driving the current loop"),
        click.option("--controller", type=click.Choice(CONTROLLERS), default=None,
                     help="position law (default: the turret's)"),
        click.option("--kp", type=float, default=None, help="kP [V/rad (paper) or (rad/s)/rad (cascade)]"),
        click.option("--ki", type=float, default=None, help="kI = T/TI, per sample"),
        click.option("--kd", type=float, default=None, help="kD = TD [s] (pid only)"),
        click.option("--period", type=DURATION, default=None, help="control period, e.g. 1ms"),
        click.option("--no-limits", "no_limits", is_flag=True,
                     help="no voltage, current or output limits (the paper's simulations)"),
        click.option("--sea-state", "sea_state", type=click.FloatRange(0, 9), default=None,
                     help="ship motion at this sea state (18 kn, bow-quartering seas)"),
        click.option("--seed", type=click.IntRange(min=0), default=None, help="random seed"),
    ]
    return functools.reduce(lambda acc, opt: opt(acc), reversed(opts), f)
