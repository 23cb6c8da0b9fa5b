"""How every benchmark records its figures: a JSON file and, beside it, the markdown table it prints."""

from __future__ import annotations

import json
from pathlib import Path


def save_results(output: Path, results: dict, table: str) -> None:
    """Write ``results`` to ``output`` as JSON and ``table`` to the ``.md`` file beside it, and print the table."""
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(json.dumps(results, indent=2) + "\n")
    output.with_suffix(".md").write_text(table + "\n")
    print(table)
