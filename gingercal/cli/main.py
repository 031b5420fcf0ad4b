"""The top-level ``gingercal`` command: global options, command registration, errors -> exit codes."""

from __future__ import annotations

import importlib
import importlib.util
import logging
import sys
import traceback

import typer
from rich.markup import escape
from typer.core import TyperGroup

from gingercal._version import __version__
from gingercal.cli.console import err_console, state
from gingercal.errors import GingercalError

# Command modules, in the order their commands appear in --help.  Each exposes
# ``register(app)``.  A module not yet written is skipped, so that work in
# progress on one command never breaks the others.
COMMAND_MODULES = [
    "gingercal.cli.materials",
    "gingercal.cli.calibrate",
    "gingercal.cli.pipeline",
    "gingercal.cli.samples",
    "gingercal.cli.fill",
    "gingercal.cli.repose_image",
    "gingercal.cli.simulate",
    "gingercal.cli.validate",
    "gingercal.cli.optimise",
    "gingercal.cli.optimise_run",
    "gingercal.cli.optimise_validate",
    "gingercal.cli.diagnose",
]


class GingercalGroup(TyperGroup):
    """Runs a command and turns a :class:`GingercalError` (or an OS error on a user's file)
    into one line on stderr and a non-zero exit; ``--verbose`` adds the traceback."""

    def invoke(self, ctx: typer.Context):
        try:
            return super().invoke(ctx)
        except GingercalError as exc:
            self._report(ctx, str(exc), exc.exit_code)
        except (FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError) as exc:
            name = getattr(exc, "filename", None) or ""
            self._report(ctx, f"{name}: {exc.strerror or exc}", 4)

    @staticmethod
    def _report(ctx: typer.Context, message: str, code: int) -> None:
        if state.verbose:
            err_console.print(traceback.format_exc(), markup=False, highlight=False)
        err_console.print(f"[bold red]error:[/bold red] {escape(message)}", soft_wrap=True)
        ctx.exit(code)


app = typer.Typer(
    cls=GingercalGroup,
    name="gingercal",
    help="From a 3D scan of an irregular seed piece to a calibrated, validated DEM model.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"gingercal {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Show tracebacks and debug logging."),
    version: bool = typer.Option(
        False, "--version", callback=_version_callback, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """gingercal: shape → clump → bench calibration → simulation → optimisation → diagnosis."""
    state.verbose = verbose
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
        force=True,
    )


def _register_all() -> None:
    for name in COMMAND_MODULES:
        if importlib.util.find_spec(name) is None:
            continue
        importlib.import_module(name).register(app)


_register_all()


def run() -> None:
    """Console-script entry point."""
    app()
