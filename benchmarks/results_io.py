"""How every benchmark records its figures: a JSON file and, beside it, the markdown table it prints."""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path


def save_results(output: Path, results: dict, table: str) -> None:
    """Write ``results`` to ``output`` as JSON and ``table`` to the ``.md`` file beside it, and print the table."""
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(json.dumps(results, indent=2) + "\n")
    output.with_suffix(".md").write_text(table + "\n")
    print(table)


def table_row(cells: Sequence[object]) -> str:
    """One markdown table line, ``| a | b |``; an empty cell is written ``| |``.

    :param cells: the cells, each written as ``str`` gives it.
    """
    # single spaces between every cell and bar, none doubled by an empty cell (the committed tables' style)
    return " ".join(["|", *(part for cell in cells for part in (str(cell), "|") if part)])


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[object]]) -> list[str]:
    """The lines of a markdown table: the header, its rule (``|---|``), then one line per row.

    :param header: the column titles.
    :param rows: the rows' cells, formatted (see :func:`table_row`).
    """
    return [table_row(header), "|" + "---|" * len(header), *(table_row(row) for row in rows)]
