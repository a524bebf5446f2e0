"""What every command shares: user errors become one `error:` line and a non-zero exit code."""
from __future__ import annotations

import contextlib

import typer

from echo_data.store.errors import DatasetError


@contextlib.contextmanager
def user_errors():
    """Print a DatasetError as `error: <file>: <what> (<fix>)` and exit 1, without a traceback."""
    try:
        yield
    except DatasetError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1)
