"""A campaign's folder: the journal of finished runs and the results table.

``DIR/journal.jsonl`` gets one JSON line per finished run, flushed and fsync'ed before
the next result is taken, so Ctrl-C, a killed worker or a killed command loses no
finished run; a line torn by a kill mid-write is dropped when the journal is reopened.
``DIR/runs.parquet`` is the table compacted from the journal (one row per run, sorted by
run id, the campaign's metrics in the file's metadata), written through a temporary file
and renamed, so it is never half written. ``DIR/campaign.json`` names the spec.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from fdi_evaluation.campaign.engine import SCORE_COLUMNS

JOURNAL = 'journal.jsonl'
TABLE = 'runs.parquet'
PLAN = 'campaign.json'
METADATA_KEY = b'campaign'


class StoreError(ValueError):
    """A campaign folder that cannot be used as asked."""


def _json_value(value: Any) -> Any:
    return None if isinstance(value, float) and math.isnan(value) else value


class Journal:
    """Append-only JSON lines of finished rows, each on disk before :meth:`append` returns."""

    def __init__(self, folder: Path):
        self.path = folder / JOURNAL
        self.rows = read_journal(self.path, repair=True)
        self._file = self.path.open('a', encoding='utf-8')

    @property
    def done(self) -> set[str]:
        return {row['run_id'] for row in self.rows}

    def append(self, row: Mapping[str, Any]) -> None:
        line = json.dumps({k: _json_value(v) for k, v in row.items()}, allow_nan=False)
        self._file.write(line + '\n')
        self._file.flush()
        os.fsync(self._file.fileno())
        self.rows.append(dict(row))

    def close(self) -> None:
        self._file.close()


def read_journal(path: Path, repair: bool = False) -> list[dict[str, Any]]:
    """Rows of a journal; a torn last line (a kill mid-write) is dropped, and with
    ``repair`` cut off the file so that appending continues on a clean line."""
    if not path.exists():
        return []
    data = path.read_bytes()
    rows, good_end, start = [], 0, 0
    while start < len(data):
        end = data.find(b'\n', start)
        if end < 0:            # no newline: the last write did not finish
            break
        try:
            rows.append(json.loads(data[start:end]))
        except json.JSONDecodeError:
            line = data.count(b'\n', 0, start) + 1
            raise StoreError(f'{path}:{line}: not a journal line (the file is damaged)') \
                from None
        good_end = start = end + 1
    if repair and good_end < len(data):
        with path.open('r+b') as file:
            file.truncate(good_end)
    return rows


_ARROW_TYPES = {'bool': pa.bool_(), 'double': pa.float64(), 'string': pa.string()}


def schema(columns: Iterable[str], rows: list[Mapping[str, Any]]) -> pa.Schema:
    """Column types: the score columns' declared ones, the others from their values."""
    fields = []
    for name in columns:
        if name in SCORE_COLUMNS:
            fields.append(pa.field(name, _ARROW_TYPES[SCORE_COLUMNS[name]]))
            continue
        sample = next((row[name] for row in rows if row.get(name) is not None), None)
        kind = (pa.bool_() if isinstance(sample, bool) else pa.int64()
                if isinstance(sample, int) else pa.string() if isinstance(sample, str)
                else pa.float64())
        fields.append(pa.field(name, kind))
    return pa.schema(fields)


def write_table(folder: Path, rows: list[Mapping[str, Any]], metadata: Mapping[str, Any]
                ) -> Path:
    """Compact ``rows`` (one per run id) into ``folder/runs.parquet``, atomically."""
    unique = {row['run_id']: row for row in rows}
    if len(unique) != len(rows):
        raise StoreError(f'{folder}: {len(rows) - len(unique)} duplicate run ids in the '
                         'journal')
    ordered = [unique[key] for key in sorted(unique)]
    columns = list(ordered[0]) if ordered else ['run_id', *SCORE_COLUMNS]
    table = pa.Table.from_pylist(ordered, schema=schema(columns, ordered))
    table = table.replace_schema_metadata({METADATA_KEY: json.dumps(dict(metadata))})
    target = folder / TABLE
    temporary = folder / (TABLE + '.tmp')
    pq.write_table(table, temporary)
    os.replace(temporary, target)
    return target


def read_table(folder: Path) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """(rows, campaign metadata) of ``folder/runs.parquet``."""
    path = folder / TABLE if folder.is_dir() else folder
    if not path.exists():
        raise StoreError(f'{path}: no results table (run the campaign first)')
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as error:
        raise StoreError(f'{path}: not a results table ({error})') from None
    raw = (table.schema.metadata or {}).get(METADATA_KEY)
    if raw is None:
        raise StoreError(f'{path}: no campaign metadata: not written by the campaign command')
    return table.to_pylist(), json.loads(raw)


def write_plan(folder: Path, plan: Mapping[str, Any]) -> None:
    temporary = folder / (PLAN + '.tmp')
    temporary.write_text(json.dumps(dict(plan), indent=1))
    os.replace(temporary, folder / PLAN)


def read_plan(folder: Path) -> dict[str, Any] | None:
    path = folder / PLAN
    return json.loads(path.read_text()) if path.exists() else None
