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

from jackknife_ros.common.paths import config_dir, resolve_config
from jackknife_ros.common.yamlio import YamlError, read_yaml

_SETTING = 'jackknife_setting'
_SECTION = 'jackknife_section'
#: The key of a :class:`ConfigError` about the file as a whole.
FILE_KEY = '<file>'
#: Top-level key every configuration file may carry as free text.
DESCRIPTION_KEY = 'description'


class ConfigError(ValueError):
    """A configuration value is invalid; the message names the file, the key and the problem."""

    def __init__(self, source: str, key: str, problem: str) -> None:
        self.source = source
        self.key = key
        self.problem = problem
        # A whole-file problem (unreadable, not YAML) has no key to name.
        super().__init__(f'{source}: {problem}' if key == FILE_KEY else f'{source}: {key}: {problem}')


def find_config(name: str | Path, prefix: str = '') -> Path:
    """The file a config reference names (a path, or a name in ``config/`` such as ``half_gvw``),
    else a :class:`ConfigError` (listing the names with ``prefix`` that exist)."""
    p = resolve_config(name, prefix=prefix)
    if p.exists():
        return p
    known: list[str] = []
    if prefix:
        try:
            known = sorted(f.stem.removeprefix(prefix) for f in config_dir().glob(f'{prefix}*.yaml'))
        except FileNotFoundError:
            pass
    hint = f'; names in config/: {", ".join(known)}' if known else ''
    raise ConfigError(str(name), FILE_KEY, f'no such file{hint}')


def read_config_yaml(path: str | Path) -> Any:
    """Parsed YAML of a configuration file; a read or parse failure is a :class:`ConfigError`
    naming the file (every config loader of the project reads through here)."""
    try:
        return read_yaml(path)
    except YamlError as exc:
        raise ConfigError(str(path), FILE_KEY, str(exc).split(': ', 1)[-1]) from None


# --------------------------------------------------------------------------------------------------
# the number check
# --------------------------------------------------------------------------------------------------
def _fmt(x: float) -> str:
    if float(x).is_integer() and abs(x) < 1e16:
        return str(int(x))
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
    def allowed(finite: bool = False) -> str:
        noun = ('finite ' if finite else '') + ('integer' if integer else 'number')
        if lt is None and le is None and (gt == 0 or ge == 0) and not (gt is not None and ge is not None):
            text = f'a {"positive" if gt == 0 else "non-negative"} {noun}'
        else:
            rng = bounds_text(gt, ge, lt, le)
            text = f'{"an" if noun[0] == "i" else "a"} {noun}{" " + rng if rng else ""}'
        return f'{text}{f" ({unit})" if unit else ""}'

    ok_type = isinstance(value, int) if integer else isinstance(value, (int, float))
    if isinstance(value, bool) or not ok_type:
        return f'must be {allowed()}, got {value!r}'
    x = float(value)
    if not math.isfinite(x):
        return f'must be {allowed(finite=True)}, got {value!r}'
    if ((gt is not None and not x > gt) or (ge is not None and not x >= ge)
            or (lt is not None and not x < lt) or (le is not None and not x <= le)):
        return f'must be {allowed()}, got {value!r}'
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
_KINDS = ('bool', 'int', 'float', 'str', 'floats', 'ints', 'strings')
_VECTORS = ('floats', 'ints', 'strings')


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
    required: bool = False
    optional: bool = False

    def allowed(self) -> str:
        """What a valid value looks like, for error messages and the tables."""
        if self.optional:
            return replace(self, optional=False).allowed() + ', or null'
        if self.kind == 'bool':
            return 'true or false'
        if self.choices:
            return 'one of ' + ', '.join(self.choices)
        if self.kind == 'str':
            return 'text' if self.allow_empty else 'non-empty text'
        rng = bounds_text(self.gt, self.ge, self.lt, self.le)
        if self.kind in _VECTORS:
            what = {'floats': 'numbers', 'ints': 'integers', 'strings': 'strings'}[self.kind]
            n = f'{self.length} ' if self.length else ''
            return f'list of {n}{what}' + (f', each {rng}' if rng else '')
        return rng or 'any finite number'

    def _problem_item(self, x: Any) -> str | None:
        if self.kind in ('float', 'floats', 'int', 'ints'):
            return number_problem(x, gt=self.gt, ge=self.ge, lt=self.lt, le=self.le,
                                  integer=self.kind in ('int', 'ints'), unit=self.unit)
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
        if value is None and self.optional:
            return None
        if self.kind in _VECTORS:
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
        if value is None:
            return None
        if self.kind == 'float':
            return float(value) * self.scale
        if self.kind == 'floats':
            return tuple(float(x) * self.scale for x in value)
        if self.kind in ('ints', 'strings'):
            return tuple(value)
        return value

    def from_si(self, value: Any) -> Any:
        """The field's SI value in file units (for checks and documentation)."""
        if value is None:
            return None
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
        if default and all(isinstance(x, int) and not isinstance(x, bool) for x in default):
            return 'ints'
        return 'floats'
    raise TypeError(f'a setting default must be bool, int, float, str or a tuple, got {default!r}')


def setting(default: Any, unit: str, doc: str, *, key: str | None = None, gt: float | None = None,
            ge: float | None = None, lt: float | None = None, le: float | None = None,
            choices: Sequence[str] | None = None, scale: float = 1.0, kind: str | None = None,
            allow_empty: bool = True, read_only: bool = True, any_length: bool = False) -> Any:
    """A dataclass field for one setting (see :class:`Setting`).

    ``default`` in file units (its type sets the kind: ``1.0`` is a float, ``1`` an int, a tuple of
    numbers a vector whose length is fixed by the default's unless ``any_length``); ``unit`` as
    printed ('' for none); ``doc`` one line; ``key`` the dotted YAML key (default: the field name);
    ``gt``/``ge``/``lt``/``le`` bounds in file units; ``scale`` file unit → SI (``math.pi/180`` for
    a ``_deg`` key); ``read_only`` for node parameters: False only where the node applies a change at
    run time. A ``None`` default (with ``kind``) makes the setting optional: null means "not given".
    """
    if default is None and kind is None:
        raise TypeError(f'setting {key}: a None default needs a kind')
    k = kind or _kind_of(default)
    if k not in _KINDS:
        raise ValueError(f'unknown setting kind {k!r}')
    spec = Setting(name='', key=key or '', default=default, unit=unit, doc=doc, kind=k, gt=gt, ge=ge,
                   lt=lt, le=le, choices=tuple(choices) if choices else None, scale=scale,
                   length=len(default) if k in ('floats', 'ints') and default is not None and not any_length
                   else None,
                   allow_empty=allow_empty, read_only=read_only, optional=default is None)
    problem = spec.problem(default)
    if problem:
        raise ValueError(f'default of {key or "setting"} {problem}')
    return field(default=spec.to_si(default), metadata={_SETTING: spec})


def required(unit: str, doc: str, *, kind: str = 'float', length: int | None = None,
             key: str | None = None, gt: float | None = None, ge: float | None = None,
             lt: float | None = None, le: float | None = None, scale: float = 1.0,
             choices: Sequence[str] | None = None, allow_empty: bool = False) -> Any:
    """A dataclass field for a setting without a default: a file must give it (see :func:`setting`;
    ``length`` fixes a vector's length). Required fields come before defaulted ones."""
    if kind not in _KINDS:
        raise ValueError(f'unknown setting kind {kind!r}')
    spec = Setting(name='', key=key or '', default=None, unit=unit, doc=doc, kind=kind, gt=gt, ge=ge,
                   lt=lt, le=le, scale=scale, length=length, required=True,
                   choices=tuple(choices) if choices else None, allow_empty=allow_empty)
    return field(metadata={_SETTING: spec})


@dataclass(frozen=True)
class Section:
    """A nested configuration at ``key`` (a YAML mapping); ``default`` its value when the file does
    not give it (None: the class's defaults)."""

    name: str
    key: str
    cls: type
    doc: str
    default: Any = None

    def base(self) -> Any:
        return self.default if self.default is not None else self.cls()


def section(cls: type, key: str, doc: str, default: Any = None) -> Any:
    """A dataclass field holding a nested :class:`Config` read from the YAML mapping ``key``; a key
    the file leaves out keeps its value in ``default`` (an instance; None: the class defaults)."""
    spec = Section('', key, cls, doc, default)
    return field(default_factory=spec.base, metadata={_SECTION: spec})


def _resolved(f: Field, meta_key: str) -> Any:
    spec = f.metadata[meta_key]
    return replace(spec, name=f.name, key=spec.key or f.name)


C = TypeVar('C', bound='Config')


class Config:
    """Base of the declarative configurations (frozen dataclasses of :func:`setting` fields).

    A plain (non-setting) field named ``source`` receives the file name on loading; other plain
    fields are the caller's (``from_mapping(..., field=value)``), read from :attr:`OTHER_KEYS`.
    """

    #: Keys of the class's mapping that its caller reads (they are not rejected as unknown).
    OTHER_KEYS: ClassVar[frozenset[str]] = frozenset()

    @classmethod
    def settings(cls) -> tuple[Setting, ...]:
        """The class's own settings, in declaration order (sections not included)."""
        return tuple(_resolved(f, _SETTING) for f in fields(cls) if _SETTING in f.metadata)

    @classmethod
    def sections(cls) -> tuple[Section, ...]:
        return tuple(_resolved(f, _SECTION) for f in fields(cls) if _SECTION in f.metadata)

    @classmethod
    def all_settings(cls, prefix: str = '', base: Any = None) -> Iterator[tuple[str, Setting]]:
        """Every setting with its full dotted key, nested sections included; with ``base`` (an
        instance) the defaults shown are its values."""
        for s in cls.settings():
            if base is not None:
                s = replace(s, default=s.from_si(getattr(base, s.name)))
            yield prefix + s.key, s
        for sec in cls.sections():
            sub = getattr(base, sec.name) if base is not None else sec.default
            yield from sec.cls.all_settings(f'{prefix}{sec.key}.', sub)

    @classmethod
    def setting(cls, name: str) -> Setting:
        """The setting of field ``name``."""
        for s in cls.settings():
            if s.name == name:
                return s
        raise KeyError(name)

    @classmethod
    def from_mapping(cls: type[C], data: Mapping[str, Any] | None, source: str = '<dict>', *,
                     prefix: str = '', validate: bool = True, base: C | None = None, **fixed: Any) -> C:
        """Build (and validate) from a mapping laid out like the YAML file. A missing key keeps its
        value in ``base`` (default: the declared default); ``fixed`` sets plain fields. Every error
        is a :class:`ConfigError` naming ``source`` and the dotted key (``prefix`` + key)."""
        if data is None:
            data = {}
        mapping(source, prefix.rstrip('.') or '<root>', data)
        allowed_extra = set(cls.OTHER_KEYS) | ({DESCRIPTION_KEY} if not prefix else set())
        kw: dict[str, Any] = {}
        _read_tree(source, prefix, data, _key_tree(cls), kw, allowed_extra, base)
        for s in cls.settings():
            if s.required and s.name not in kw and base is None:
                raise ConfigError(source, prefix + s.key, f'missing required key ({s.doc})')
        kw.update(fixed)
        if 'source' in {f.name for f in fields(cls)} and 'source' not in kw:
            kw['source'] = source
        cfg = replace(base, **kw) if base is not None else cls(**kw)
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
        """The defaults laid out like the YAML file, in file units (required settings left out)."""
        return _nest((k, s.default) for k, s in cls.all_settings() if not s.required)

    def to_mapping(self) -> dict[str, Any]:
        """The values laid out like the YAML file, in file units."""
        return _nest((k, s.default) for k, s in type(self).all_settings(base=self))


def _nest(items: Iterator[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, v in items:
        node = out
        *parents, last = key.split('.')
        for p in parents:
            node = node.setdefault(p, {})
        node[last] = list(v) if isinstance(v, tuple) else v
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
               kw: dict[str, Any], extra: set[str], base: Any) -> None:
    check_keys(source, prefix, data, set(tree) | extra)
    for k, v in data.items():
        if k not in tree:
            continue        # description, or a key the caller reads
        spec = tree[k]
        key = f'{prefix}{k}'
        if isinstance(spec, Setting):
            kw[spec.name] = spec.parse(source, key, v)
        elif isinstance(spec, Section):
            sub = getattr(base, spec.name) if base is not None else spec.base()
            kw[spec.name] = spec.cls.from_mapping(v, source, prefix=f'{key}.', validate=False, base=sub)
        else:
            _read_tree(source, f'{key}.', mapping(source, key, v), spec, kw, set(), base)


# --------------------------------------------------------------------------------------------------
# documentation
# --------------------------------------------------------------------------------------------------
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
        return '`[' + ', '.join(_float(x) if isinstance(x, float) else str(x) for x in v) + ']`'
    if isinstance(v, str):
        return f"`'{v}'`" if v == '' else f'`{v}`'
    return f'`{v}`'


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
        for key, s in cls.all_settings(prefix):
            if only is not None and s.name not in only:
                continue
            row = [f'`{key}`', 'required' if s.required else _cell(s.default), s.unit or '–', s.allowed(),
                   _text(s.doc)]
            if read_only_column:
                row.insert(4, 'no' if s.read_only else 'yes')
            lines.append('| ' + ' | '.join(row) + ' |')
    return '\n'.join(lines)
