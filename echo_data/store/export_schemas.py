"""Write the machine-readable format description into schemas/: `python -m echo_data.store.export_schemas schemas`."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from echo_data.store.metadata import DATASET_JSON_SCHEMA
from echo_data.store.tables import TABLE_SCHEMAS, schema_to_json


def schema_files() -> dict[str, str]:
    """File name -> text of every file under schemas/ that is generated from the code."""
    files = {"dataset.schema.json": DATASET_JSON_SCHEMA}
    files.update({f"{name}.arrow.json": schema_to_json(schema) for name, schema in TABLE_SCHEMAS.items()})
    return {name: json.dumps(content, indent=2) + "\n" for name, content in files.items()}


def main(out: str) -> None:
    for name, text in schema_files().items():
        (Path(out) / name).write_text(text)


if __name__ == "__main__":
    main(sys.argv[1])
