"""Deterministic CSV and Markdown output for study rows.

Numbers are written with a fixed format (6 significant digits) and columns in a fixed order, so
the same rows always give byte-identical files; ``None`` and non-finite values are empty cells.
"""
from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence


def fmt(v: Any, digits: int = 6) -> str:
    """One cell: floats to ``digits`` significant digits, ``None``/nan empty, bools lower-case."""
    if v is None:
        return ''
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return ''
        s = f'{v:.{digits}g}'
        return '0' if s == '-0' else s
    if isinstance(v, (dict, list, tuple)):
        return json.dumps(v, sort_keys=True, separators=(',', ':'))
    return str(v)


def columns(rows: Sequence[Mapping[str, Any]], first: Sequence[str] = ()) -> list[str]:
    """``first`` (those present), then every other key in order of first appearance."""
    seen: dict[str, None] = {}
    for k in first:
        if any(k in r for r in rows):
            seen[k] = None
    for r in rows:
        for k in r:
            seen.setdefault(k, None)
    return list(seen)


def write_csv(path: Path, rows: Sequence[Mapping[str, Any]], first: Sequence[str] = ()) -> list[str]:
    """Write ``rows`` to ``path`` (LF line ends); return the column order used."""
    cols = columns(rows, first)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator='\n')
    w.writerow(cols)
    for r in rows:
        w.writerow([fmt(r.get(c)) for c in cols])
    Path(path).write_text(buf.getvalue(), encoding='utf-8')
    return cols


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline='', encoding='utf-8') as f:
        return list(csv.DictReader(f))


def md_table(header: Sequence[str], body: Iterable[Sequence[Any]], align: str | None = None) -> str:
    """A GitHub Markdown table. ``align``: one of ``l r c`` per column (default: first left, rest right)."""
    header = [str(h) for h in header]
    align = align or ('l' + 'r' * (len(header) - 1))
    rule = {'l': ':---', 'r': '---:', 'c': ':---:'}
    lines = ['| ' + ' | '.join(header) + ' |', '| ' + ' | '.join(rule[a] for a in align) + ' |']
    for row in body:
        cells = [c if isinstance(c, str) else fmt(c, 3) for c in row]
        lines.append('| ' + ' | '.join(c.replace('|', '\\|') for c in cells) + ' |')
    return '\n'.join(lines)


def num(v: Any, digits: int = 1, unit: str = '') -> str:
    """Readable number for Markdown prose and cells ('—' when missing)."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return '—'
    return f'{v:.{digits}f}{unit}'
