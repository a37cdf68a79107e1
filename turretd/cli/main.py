"""Entry point of the ``turretd`` command."""

from __future__ import annotations

import sys

import click

from .. import __version__
from ..errors import TurretdError


class _Group(click.Group):
    """Turns turretd's own errors into one clear line and exit status 2."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except TurretdError as err:
            click.echo(f"turretd: error: {err}", err=True)
            sys.exit(2)
        except ValueError as err:
            click.echo(f"turretd: error: {err}", err=True)
            sys.exit(2)


@click.group(cls=_Group)
@click.version_option(__version__, prog_name="turretd")
def cli() -> None:
    """turretd: control daemon and simulator for ship-borne electro-optical turrets."""


def _register() -> None:
    from .bench import bench_cmd
    from .campaign import campaign_cmd, fault_table_cmd
    from .client import COMMANDS
    from .log import log_group
    from .demo import demo_cmd, soak_cmd
    from .hil import inject_cmd, run_cmd, sim_cmd
    from .identify import identify_cmd
    from .tune import tune_cmd
    from .router import router_cmd
    from .console import console_cmd
    from .adapt import adapt_cmd
    from .paper import paper_cmd
    from .presets import presets_cmd
    from .protocol import protocol_cmd
    from .los import joint_cmd, point_cmd, point_offline_cmd, stabilise_cmd
    from .step import step_cmd
    from .track import track_cmd
    cli.add_command(step_cmd)
    cli.add_command(identify_cmd)
    cli.add_command(tune_cmd)
    cli.add_command(router_cmd)
    cli.add_command(console_cmd)
    cli.add_command(adapt_cmd)
    cli.add_command(stabilise_cmd)
    cli.add_command(point_cmd)
    cli.add_command(joint_cmd)
    cli.add_command(point_offline_cmd)
    cli.add_command(track_cmd)
    cli.add_command(demo_cmd)
    cli.add_command(soak_cmd)
    cli.add_command(bench_cmd)
    cli.add_command(campaign_cmd)
    cli.add_command(fault_table_cmd)
    cli.add_command(log_group)
    for c in COMMANDS:
        cli.add_command(c)
    cli.add_command(sim_cmd)
    cli.add_command(inject_cmd)
    cli.add_command(run_cmd)
    cli.add_command(paper_cmd)
    cli.add_command(presets_cmd)
    cli.add_command(protocol_cmd)


_register()


def main() -> None:
    cli(prog_name="turretd")


if __name__ == "__main__":
    main()
