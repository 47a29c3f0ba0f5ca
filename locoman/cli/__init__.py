"""The `locoman` command line: each command is a thin shell over the library.

Command modules import their heavy dependencies (torch, mujoco, placo) inside the command
functions, so `locoman validate`, `graph` and `schema` start fast.
"""

from __future__ import annotations

import click

from locoman import __version__


class _Main(click.Group):
    """The command group; a plugin that cannot be loaded is one line and exit 2, whichever command
    first needs it."""

    def invoke(self, ctx: click.Context) -> object:
        from locoman.plugins import PluginError

        try:
            return super().invoke(ctx)
        except PluginError as error:
            raise _PluginFailure(str(error)) from None


class _PluginFailure(click.ClickException):
    exit_code = 2


@click.group(cls=_Main, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="locoman")
def main() -> None:
    """Humanoid loco-manipulation tasks as YAML state machines: validate, draw, run, train."""


def _register() -> None:
    """Add the commands of every `locoman/cli/*_commands.py` module (each lists them in COMMANDS)."""
    import importlib
    import pkgutil

    import locoman.cli as package

    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
        if info.name.endswith("_commands"):
            module = importlib.import_module(f"locoman.cli.{info.name}")
            for command in module.COMMANDS:
                main.add_command(command)


_register()
