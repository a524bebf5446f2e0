"""`echo-data`: dataset commands. Each command group lives in its own module and registers itself here."""
from __future__ import annotations

import typer

from cli import data_export, data_mcap, data_sim, data_store, data_teacher, data_voxelize

app = typer.Typer(help="ECHO datasets: generate, import, voxelize, cache teacher features, validate, inspect.",
                  no_args_is_help=True, add_completion=False,
                  rich_markup_mode=None)

for module in (data_export, data_mcap, data_sim, data_store, data_teacher, data_voxelize):
    module.register(app)
