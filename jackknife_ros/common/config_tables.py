"""Markdown tables of declared settings (:mod:`jackknife_ros.common.config`): key, default, unit,
allowed values and meaning, as ``docs/gen_parameter_tables.py`` writes them into the README."""
from __future__ import annotations

from dataclasses import replace
from typing import Any, Iterator, Sequence

from jackknife_ros.common.config import Config, Section, Setting


def documented(cls: type[Config], prefix: str = '', base: Any = None) -> Iterator[tuple[str, Setting]]:
    """The rows of ``cls``'s table: every setting with its full dotted key in declaration order,
    nested sections and entries included (names as ``Entries.key_pattern`` shows them); with
    ``base`` (an instance) the defaults shown are its values."""
    for d in cls.declarations():
        if isinstance(d, Setting):
            yield prefix + d.key, (d if base is None else replace(d, default=d.from_si(getattr(base, d.name))))
        elif isinstance(d, Section):
            yield from documented(d.cls, f'{prefix}{d.key}.', getattr(base, d.name) if base is not None else d.default)
        else:
            key = f'{prefix}{d.key}{"" if d.listed else "."}{d.key_pattern()}'
            if d.cls is not None:
                yield from documented(d.cls, key + '.')
            else:       # an optional entry's value is "not given" until a name is
                yield key, (replace(d.item, required=False) if d.optional else d.item)


def _float(x: float) -> str:
    text = f'{x:g}'
    return text if any(c in text for c in '.en') else text + '.0'   # a float reads as one


def _cell(v: Any) -> str:
    if v is None:
        return '`null`'
    if isinstance(v, bool):
        return f'`{str(v).lower()}`'
    if isinstance(v, float):
        return f'`{_float(v)}`'
    if isinstance(v, tuple):
        return f'`{_list(v)}`'
    if isinstance(v, str):
        return f"`'{v}'`" if v == '' else f'`{v}`'
    return f'`{v}`'


def _list(v: tuple) -> str:
    return '[' + ', '.join(_list(x) if isinstance(x, tuple) else _float(x) if isinstance(x, float) else str(x)
                           for x in v) + ']'


def _text(doc: str) -> str:
    return doc.replace('|', '\\|').replace('<', '&lt;').replace('>', '&gt;')


def markdown_table(parts: Sequence[tuple[type[Config], str]], *, read_only_column: bool = False,
                   only: Sequence[str] | None = None) -> str:
    """The settings of each ``(class, key prefix)`` as one Markdown table: key, default, unit,
    allowed values, meaning (and for node parameters whether a run-time change is applied).
    ``only`` restricts the rows to those field names."""
    head = ['key', 'default', 'unit', 'allowed', 'meaning']
    if read_only_column:
        head.insert(4, 'run-time change')
    lines = ['| ' + ' | '.join(head) + ' |', '|' + ' --- |' * len(head)]
    for cls, prefix in parts:
        for key, s in documented(cls, prefix):
            if only is not None and s.name not in only:
                continue
            row = [f'`{key}`', 'required' if s.required else _cell(s.default), s.unit or '–', s.allowed(),
                   _text(s.doc)]
            if read_only_column:
                row.insert(4, 'no' if s.read_only else 'yes')
            lines.append('| ' + ' | '.join(row) + ' |')
    return '\n'.join(lines)
