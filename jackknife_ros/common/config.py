"""Configuration declared once: every setting's type, unit, bounds, default and doc in one place.

A configuration is a frozen dataclass deriving from :class:`Config` whose fields are made with
:func:`setting` (one value) or :func:`section` (a nested configuration). From that single
declaration come

* the loader, :meth:`Config.from_mapping`: the YAML layout (dotted keys, e.g. ``ekf.gate_nis``),
  unknown keys rejected, types and bounds checked, file units (``_deg``, ``_kph``) converted to SI;
* the validation, :meth:`Config.validate`: every setting's own bounds plus the relations between
  settings a class states in :meth:`Config.relation_problems`;
* the ROS parameter descriptors of a node (:func:`jackknife_ros.nodes.plumbing.declare_parameters`:
  type, range, ``read_only``, description);
* the documentation tables (:func:`markdown_table`, written into the README by
  ``docs/gen_parameter_tables.py``).

Adding a setting is one line in its dataclass; its YAML file (if it has one) then documents the
value, which ``test/test_config_schema.py`` checks against the declared default.

The one number check of the project is :func:`number`; every error is a :class:`ConfigError` naming
the file, the key, the value and what is allowed. No ROS import here.
"""
from __future__ import annotations

import math
from dataclasses import Field, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, ClassVar, Iterator, Mapping, Sequence, TypeVar

from jackknife_ros.common.yamlio import YamlError, read_yaml

_SETTING = 'jackknife_setting'
_SECTION = 'jackknife_section'
#: Top-level key every configuration file may carry as free text.
DESCRIPTION_KEY = 'description'


class ConfigError(ValueError):
    """A configuration value is invalid; the message names the file, the key and the problem."""

    def __init__(self, source: str, key: str, problem: str) -> None:
        self.source = source
        self.key = key
        self.problem = problem
        super().__init__(f'{source}: {key}: {problem}')


def read_config_yaml(path: str | Path) -> Any:
    """Parsed YAML of a configuration file; a read or parse failure is a :class:`ConfigError`
    naming the file (every config loader of the project reads through here)."""
    try:
        return read_yaml(path)
    except YamlError as exc:
        raise ConfigError(str(path), '<file>', str(exc).split(': ', 1)[-1]) from None


# --------------------------------------------------------------------------------------------------
# the number check
# --------------------------------------------------------------------------------------------------
def _fmt(x: float) -> str:
    return f'{x:g}'


def bounds_text(gt: float | None = None, ge: float | None = None, lt: float | None = None,
                le: float | None = None) -> str:
    """``'> 0'``, ``'in (0, 1]'``, ``'≥ 0'`` …: the allowed range as people write it."""
    lo = (f'({_fmt(gt)}' if gt is not None else f'[{_fmt(ge)}' if ge is not None else None)
    hi = (f'{_fmt(lt)})' if lt is not None else f'{_fmt(le)}]' if le is not None else None)
    if lo and hi:
        return f'in {lo}, {hi}'
    if lo:
        return f'> {_fmt(gt)}' if gt is not None else f'≥ {_fmt(ge)}'
    if hi:
        return f'< {_fmt(lt)}' if lt is not None else f'≤ {_fmt(le)}'
    return ''


def number_problem(value: Any, *, gt: float | None = None, ge: float | None = None,
                   lt: float | None = None, le: float | None = None, integer: bool = False,
                   unit: str = '') -> str | None:
    """Why ``value`` is not an acceptable number (None if it is): finite, of the right type, within
    the bounds. ``bool`` is never a number (YAML ``yes``/``on`` are booleans)."""
    kind = 'an integer' if integer else 'a number'
    rng = bounds_text(gt, ge, lt, le)
    allowed = f'{kind}{" " + rng if rng else ""}{f" ({unit})" if unit else ""}'
    ok_type = isinstance(value, int) if integer else isinstance(value, (int, float))
    if isinstance(value, bool) or not ok_type:
        return f'must be {allowed}, got {value!r}'
    x = float(value)
    if not math.isfinite(x):
        return f'must be {allowed} (finite), got {value!r}'
    if ((gt is not None and not x > gt) or (ge is not None and not x >= ge)
            or (lt is not None and not x < lt) or (le is not None and not x <= le)):
        return f'must be {allowed}, got {value!r}'
    return None


def number(source: str, key: str, value: Any, *, gt: float | None = None, ge: float | None = None,
           lt: float | None = None, le: float | None = None, integer: bool = False,
           unit: str = '') -> Any:
    """``value`` as a float (or int with ``integer``) if it is a finite number within the bounds,
    else a :class:`ConfigError` naming ``source``, ``key``, the value and what is allowed."""
    problem = number_problem(value, gt=gt, ge=ge, lt=lt, le=le, integer=integer, unit=unit)
    if problem:
        raise ConfigError(source, key, problem)
    return int(value) if integer else float(value)


def mapping(source: str, key: str, value: Any) -> Mapping[str, Any]:
    """``value`` if it is a mapping, else a :class:`ConfigError`."""
    if not isinstance(value, Mapping):
        raise ConfigError(source, key, f'must be a mapping, got {type(value).__name__}')
    return value


def check_keys(source: str, prefix: str, data: Mapping[str, Any], allowed: set[str] | frozenset[str],
               required: set[str] | frozenset[str] = frozenset()) -> None:
    """Reject keys of ``data`` not in ``allowed`` and report a missing ``required`` one."""
    for k in data:
        if k not in allowed:
            raise ConfigError(source, f'{prefix}{k}', f'unknown key (allowed: {", ".join(sorted(allowed))})')
    for k in sorted(required):
        if k not in data:
            raise ConfigError(source, f'{prefix}{k}', 'missing required key')


# --------------------------------------------------------------------------------------------------
# settings
# --------------------------------------------------------------------------------------------------
_KINDS = ('bool', 'int', 'float', 'str', 'floats', 'strings')


@dataclass(frozen=True)
class Setting:
    """One configuration value. ``default`` and the bounds are in file units (what a user types);
    the dataclass field holds ``default · scale`` (SI). ``key`` is the dotted YAML key relative to
    the configuration's root; ``name`` the dataclass field."""

    name: str
    key: str
    default: Any
    unit: str
    doc: str
    kind: str
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple[str, ...] | None = None
    scale: float = 1.0
    length: int | None = None
    allow_empty: bool = True
    read_only: bool = True

    @property
    def integer(self) -> bool:
        return self.kind == 'int'

    def allowed(self) -> str:
        """What a valid value looks like, for error messages and the tables."""
        if self.kind == 'bool':
            return 'true or false'
        if self.choices:
            return 'one of ' + ', '.join(self.choices)
        if self.kind == 'str':
            return 'text' if self.allow_empty else 'non-empty text'
        rng = bounds_text(self.gt, self.ge, self.lt, self.le)
        if self.kind in ('floats', 'strings'):
            what = 'numbers' if self.kind == 'floats' else 'strings'
            n = f'{self.length} ' if self.length else ''
            return f'list of {n}{what}' + (f', each {rng}' if rng else '')
        return rng or 'any finite number'

    def _problem_item(self, x: Any) -> str | None:
        if self.kind in ('float', 'floats', 'int'):
            return number_problem(x, gt=self.gt, ge=self.ge, lt=self.lt, le=self.le,
                                  integer=self.kind == 'int', unit=self.unit)
        if self.kind == 'bool':
            return None if isinstance(x, bool) else f'must be true or false, got {x!r}'
        if not isinstance(x, str):
            return f'must be text, got {x!r}'
        if self.choices and x not in self.choices:
            return f'must be one of {", ".join(self.choices)}, got {x!r}'
        if self.kind == 'str' and not x and not self.allow_empty:
            return 'must not be empty'
        return None

    def problem(self, value: Any) -> str | None:
        """Why ``value`` (file units, as read from YAML or a ROS parameter) is not allowed."""
        if self.kind in ('floats', 'strings'):
            if not isinstance(value, (list, tuple)) or (self.length is not None and len(value) != self.length):
                return f'must be a {self.allowed()}, got {value!r}'
            for i, x in enumerate(value):
                p = self._problem_item(x)
                if p:
                    return f'[{i}] {p}'
            return None
        return self._problem_item(value)

    def parse(self, source: str, key: str, value: Any) -> Any:
        """A file value checked and converted to the field's SI value (:class:`ConfigError`)."""
        p = self.problem(value)
        if p:
            raise ConfigError(source, key, p)
        return self.to_si(value)

    def to_si(self, value: Any) -> Any:
        if self.kind == 'float':
            return float(value) * self.scale
        if self.kind == 'floats':
            return tuple(float(x) * self.scale for x in value)
        if self.kind == 'strings':
            return tuple(value)
        return value

    def from_si(self, value: Any) -> Any:
        """The field's SI value in file units (for checks and documentation)."""
        if self.kind == 'float':
            return value / self.scale
        if self.kind == 'floats':
            return tuple(x / self.scale for x in value)
        return value


def _kind_of(default: Any) -> str:
    if isinstance(default, bool):
        return 'bool'
    if isinstance(default, int):
        return 'int'
    if isinstance(default, float):
        return 'float'
    if isinstance(default, str):
        return 'str'
    if isinstance(default, tuple):
        if default and all(isinstance(x, str) for x in default):
            return 'strings'
        return 'floats'
    raise TypeError(f'a setting default must be bool, int, float, str or a tuple, got {default!r}')


def setting(default: Any, unit: str, doc: str, *, key: str | None = None, gt: float | None = None,
            ge: float | None = None, lt: float | None = None, le: float | None = None,
            choices: Sequence[str] | None = None, scale: float = 1.0, kind: str | None = None,
            allow_empty: bool = True, read_only: bool = True) -> Any:
    """A dataclass field for one setting (see :class:`Setting`).

    ``default`` in file units (its type sets the kind: ``1.0`` is a float, ``1`` an int, a tuple of
    numbers a vector whose length is fixed by the default's unless ``kind='strings'``); ``unit`` as
    printed ('' for none); ``doc`` one line; ``key`` the dotted YAML key (default: the field name);
    ``gt``/``ge``/``lt``/``le`` bounds in file units; ``scale`` file unit → SI (``math.pi/180`` for
    a ``_deg`` key); ``read_only`` for node parameters: False only where the node applies a change at
    run time.
    """
    k = kind or _kind_of(default)
    if k not in _KINDS:
        raise ValueError(f'unknown setting kind {k!r}')
    spec = Setting(name='', key=key or '', default=default, unit=unit, doc=doc, kind=k, gt=gt, ge=ge,
                   lt=lt, le=le, choices=tuple(choices) if choices else None, scale=scale,
                   length=len(default) if k == 'floats' else None, allow_empty=allow_empty,
                   read_only=read_only)
    problem = spec.problem(default)
    if problem:
        raise ValueError(f'default of {key or "setting"} {problem}')
    return field(default=spec.to_si(default), metadata={_SETTING: spec})


@dataclass(frozen=True)
class Section:
    """A nested configuration at ``key`` (a YAML mapping)."""

    name: str
    key: str
    cls: type
    doc: str


def section(cls: type, key: str, doc: str) -> Any:
    """A dataclass field holding a nested :class:`Config` read from the YAML mapping ``key``."""
    return field(default_factory=cls, metadata={_SECTION: Section('', key, cls, doc)})


def _resolved(f: Field, meta_key: str) -> Any:
    spec = f.metadata[meta_key]
    return replace(spec, name=f.name, key=spec.key or f.name)


C = TypeVar('C', bound='Config')


class Config:
    """Base of the declarative configurations (frozen dataclasses of :func:`setting` fields).

    A plain (non-setting) field named ``source`` receives the file name on loading.
    """

    #: Extra top-level keys a file may carry that are read elsewhere (none by default).
    OTHER_KEYS: ClassVar[frozenset[str]] = frozenset()

    @classmethod
    def settings(cls) -> tuple[Setting, ...]:
        """The class's own settings, in declaration order (sections not included)."""
        return tuple(_resolved(f, _SETTING) for f in fields(cls) if _SETTING in f.metadata)

    @classmethod
    def sections(cls) -> tuple[Section, ...]:
        return tuple(_resolved(f, _SECTION) for f in fields(cls) if _SECTION in f.metadata)

    @classmethod
    def all_settings(cls, prefix: str = '') -> Iterator[tuple[str, Setting]]:
        """Every setting with its full dotted key, nested sections included."""
        for s in cls.settings():
            yield prefix + s.key, s
        for sec in cls.sections():
            yield from sec.cls.all_settings(f'{prefix}{sec.key}.')

    @classmethod
    def setting(cls, name: str) -> Setting:
        """The setting of field ``name``."""
        for s in cls.settings():
            if s.name == name:
                return s
        raise KeyError(name)

    @classmethod
    def key_of(cls, name: str) -> str:
        """The YAML key of field ``name`` (for messages about relations)."""
        return cls.setting(name).key

    @classmethod
    def from_mapping(cls: type[C], data: Mapping[str, Any] | None, source: str = '<dict>', *,
                     prefix: str = '', validate: bool = True) -> C:
        """Build (and validate) from a mapping laid out like the YAML file; a missing key takes
        its default. Every error is a :class:`ConfigError` naming ``source`` and the key."""
        if data is None:
            data = {}
        mapping(source, prefix.rstrip('.') or '<root>', data)
        tree = _key_tree(cls)
        kw: dict[str, Any] = {}
        _read_tree(source, prefix, data, tree, kw, top=not prefix, other=cls.OTHER_KEYS)
        if 'source' in {f.name for f in fields(cls)} and 'source' not in kw:
            kw['source'] = source
        cfg = cls(**kw)
        if validate:
            cfg.validate(source, prefix)
        return cfg

    def validate(self, source: str | None = None, prefix: str = '') -> None:
        """Raise :class:`ConfigError` for the first value outside its bounds or relation broken."""
        src = source if source is not None else str(getattr(self, 'source', f'<{type(self).__name__}>'))
        for s in self.settings():
            p = s.problem(s.from_si(getattr(self, s.name)))
            if p:
                raise ConfigError(src, prefix + s.key, p)
        for sec in self.sections():
            getattr(self, sec.name).validate(src, f'{prefix}{sec.key}.')
        for key, problem in self.relation_problems():
            raise ConfigError(src, prefix + key, problem)

    def relation_problems(self) -> Iterator[tuple[str, str]]:
        """``(key, problem)`` for each broken relation between settings (none by default)."""
        return iter(())

    @classmethod
    def defaults(cls) -> dict[str, Any]:
        """The defaults laid out like the YAML file, in file units."""
        out: dict[str, Any] = {}
        for key, s in cls.all_settings():
            node = out
            *parents, last = key.split('.')
            for p in parents:
                node = node.setdefault(p, {})
            node[last] = list(s.default) if isinstance(s.default, tuple) else s.default
        return out

    def to_mapping(self) -> dict[str, Any]:
        """The values laid out like the YAML file, in file units."""
        out: dict[str, Any] = {}
        for s in self.settings():
            node = out
            *parents, last = s.key.split('.')
            for p in parents:
                node = node.setdefault(p, {})
            v = s.from_si(getattr(self, s.name))
            node[last] = list(v) if isinstance(v, tuple) else v
        for sec in self.sections():
            out[sec.key] = getattr(self, sec.name).to_mapping()
        return out


def _key_tree(cls: type[Config]) -> dict[str, Any]:
    """Nested dict of YAML keys: leaves are Settings or Sections."""
    tree: dict[str, Any] = {}
    for s in (*cls.settings(), *cls.sections()):
        node = tree
        *parents, last = s.key.split('.')
        for p in parents:
            node = node.setdefault(p, {})
        if last in node:
            raise TypeError(f'{cls.__name__}: key {s.key!r} declared twice')
        node[last] = s
    return tree


def _read_tree(source: str, prefix: str, data: Mapping[str, Any], tree: dict[str, Any],
               kw: dict[str, Any], top: bool, other: frozenset[str]) -> None:
    allowed = set(tree) | ({DESCRIPTION_KEY} | set(other) if top else set())
    check_keys(source, prefix, data, allowed)
    for k, v in data.items():
        if k not in tree:
            continue        # description / keys read elsewhere
        spec = tree[k]
        key = f'{prefix}{k}'
        if isinstance(spec, Setting):
            kw[spec.name] = spec.parse(source, key, v)
        elif isinstance(spec, Section):
            kw[spec.name] = spec.cls.from_mapping(v, source, prefix=f'{key}.', validate=False)
        else:
            _read_tree(source, f'{key}.', mapping(source, key, v), spec, kw, top=False, other=other)


def load(cls: type[C], path: str | Path, source: str | None = None) -> C:
    """Read a YAML file into ``cls`` (an empty file is all defaults)."""
    return cls.from_mapping(read_config_yaml(path), source or str(path))


# --------------------------------------------------------------------------------------------------
# documentation
# --------------------------------------------------------------------------------------------------
def _cell(v: Any) -> str:
    if isinstance(v, bool):
        return f'`{str(v).lower()}`'
    if isinstance(v, float):
        return f'`{v:g}`'
    if isinstance(v, tuple):
        return '`[' + ', '.join(f'{x:g}' if isinstance(x, float) else str(x) for x in v) + ']`'
    if isinstance(v, str):
        return f"`'{v}'`" if v == '' else f'`{v}`'
    return f'`{v}`'


def _text(doc: str) -> str:
    return doc.replace('|', '\\|').replace('<', '&lt;').replace('>', '&gt;')


def markdown_table(cls: type[Config], *, read_only_column: bool = False) -> str:
    """The settings of ``cls`` as a Markdown table: key, default, unit, allowed values, meaning."""
    head = ['key', 'default', 'unit', 'allowed', 'meaning']
    if read_only_column:
        head.insert(4, 'run-time change')
    lines = ['| ' + ' | '.join(head) + ' |', '|' + ' --- |' * len(head)]
    for key, s in cls.all_settings():
        row = [f'`{key}`', _cell(s.default), s.unit or '–', s.allowed(), _text(s.doc)]
        if read_only_column:
            row.insert(4, 'no' if s.read_only else 'yes')
        lines.append('| ' + ' | '.join(row) + ' |')
    return '\n'.join(lines)
