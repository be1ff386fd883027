"""The ``rainify`` command line.

``rainify INPUT --depth D --mask M -o OUT`` is the main job (docs/design.md §10); everything
else is a sub-command (``materials``, ``splash``, ``measure``, ``fit``, ``rig``,
``render``, ``job``, ``assemble``, ``bench``). A first argument that is not a
sub-command name is taken as the main job's INPUT.
"""

from __future__ import annotations

import signal
import sys
import warnings

import click

from ..errors import RainifyError, RainifyWarning

_default_showwarning = warnings.showwarning


class _RainifyGroup(click.Group):
    """A group whose unknown first argument falls through to the main job."""

    main_command_name = "composite"

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        if args and args[0] not in self.commands and args[0] not in ("--help", "-h", "--version"):
            args = [self.main_command_name, *args]
        return super().parse_args(ctx, args)

    def format_usage(self, ctx, formatter):  # noqa: D102 - click API
        formatter.write_usage(
            "rainify", "INPUT --depth D --mask M [OPTIONS] -o OUT\n       rainify COMMAND [ARGS]..."
        )


@click.group(cls=_RainifyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="rainify")
def cli() -> None:
    """Physically based rain (GN06 streaks, EGSR07 material-based splashes) for real footage.

    Run `rainify INPUT --depth D --mask M -o OUT` for the main job, or `rainify COMMAND --help`.
    """


def _register() -> None:
    from .._process import limit_blas_threads

    limit_blas_threads()  # before the commands' modules import numpy
    from . import _farm, _fit, _main, _materials

    for module in (_main, _materials, _fit, _farm):
        for command in module.COMMANDS:
            cli.add_command(command)


_register()


def _show_warning(message, category, filename, lineno, file=None, line=None):  # noqa: ARG001
    if issubclass(category, RainifyWarning):
        click.echo(f"rainify: warning: {message}", err=True)
    else:
        _default_showwarning(message, category, filename, lineno, file, line)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``rainify`` script; returns the exit status."""
    from .._process import configure_malloc
    from .._signals import install_stop_handlers, restore_handlers

    configure_malloc()
    warnings.showwarning = _show_warning
    previous = install_stop_handlers()  # SIGTERM and SIGHUP (farms, timeout) act as Ctrl-C does
    try:
        cli.main(args=argv, prog_name="rainify", standalone_mode=False)
    except RainifyError as exc:
        click.echo(f"rainify: error: {exc}", err=True)
        return exc.exit_code
    except (click.exceptions.Abort, KeyboardInterrupt) as exc:
        # click turns a KeyboardInterrupt into Abort; the signal is on the original
        signum = getattr(exc, "signum", None) or getattr(exc.__cause__, "signum", signal.SIGINT)
        named = "" if signum == signal.SIGINT else f" ({signal.Signals(signum).name})"
        click.echo(f"rainify: interrupted{named}", err=True)
        return 128 + signum
    except click.ClickException as exc:
        exc.show()
        return exc.exit_code
    except click.exceptions.Exit as exc:
        return exc.exit_code
    finally:
        restore_handlers(previous)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
