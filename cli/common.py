"""What every command shares: user errors become one `error:` line and a non-zero exit code (2 for a flag to
change, 1 for a problem with the data, 130 for Ctrl-C)."""
from __future__ import annotations

import contextlib

import typer

from echo_data.store.errors import RESUME, DatasetError, os_error

INTERRUPTED = 130  # the shell's code for a command ended by Ctrl-C
DEVICE_HELP = "auto, cpu, cuda or cuda:N"
RESUME_HELP = "continue the run in --out from its last checkpoint"


def usage_error(message: str) -> None:
    """A flag the user has to change: one `error:` line (typer's boxed message would wrap it), exit 2."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


@contextlib.contextmanager
def user_errors():
    """Print a DatasetError, or an operating system error (disk full, no permission, a file in the way), as
    `error: <file>: <what> (<fix>)` and exit 1; Ctrl-C as one line and exit 130. No traceback."""
    try:
        yield
    except DatasetError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1)
    except OSError as exc:
        typer.echo(f"error: {exc if exc.filename is None and exc.errno is None else os_error(exc)}", err=True)
        raise typer.Exit(1)
    except KeyboardInterrupt:
        typer.echo(f"error: interrupted ({RESUME})", err=True)
        raise typer.Exit(INTERRUPTED)

