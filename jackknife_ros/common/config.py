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
* the documentation tables (:func:`jackknife_ros.common.config_tables.markdown_table`, written
  into the README by ``docs/gen_parameter_tables.py``).

Adding a setting is one line in its dataclass; its YAML file (if it has one) then documents the
value, which ``test/test_config_schema.py`` checks against the declared default.

The one number check of the project is :func:`jackknife_ros.common.numbers.number_problem`; every
error is a :class:`ConfigError` naming the file, the key, the value and what is allowed. No ROS
import here.
"""
from __future__ import annotations

import copy
from dataclasses import Field, dataclass, field, fields, replace
from functools import lru_cache
from pathlib import Path
from typing import Any, ClassVar, Iterable, Iterator, Mapping, Sequence, TypeVar

from jackknife_ros.common.numbers import bounds_text, number_problem
from jackknife_ros.common.paths import config_dir, resolve_config
from jackknife_ros.common.yamlio import YamlError, read_yaml

_SETTING = 'jackknife_setting'
_SECTION = 'jackknife_section'
_ENTRIES = 'jackknife_entries'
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
            raise ConfigError(source, f'{prefix}{k}', f'unknown key (allowed: {", ".join(map(str, sorted(allowed)))})')
    for k in sorted(required):
        if k not in data:
            raise ConfigError(source, f'{prefix}{k}', 'missing required key')


# --------------------------------------------------------------------------------------------------
# settings
# --------------------------------------------------------------------------------------------------
#: ``mapping``: text keys to values that another declaration checks once they are placed (a
#: scenario matrix's dotted overrides, validated as part of the scenario they build).
_KINDS = ('bool', 'int', 'float', 'str', 'floats', 'ints', 'strings', 'matrix', 'mapping')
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
    shape: tuple[int, int] | None = None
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
        if self.kind == 'mapping':
            return 'mapping of text keys to values'
        rng = bounds_text(self.gt, self.ge, self.lt, self.le)
        if self.kind == 'matrix':
            rows, cols = self.shape
            return f'{rows} rows of {cols} numbers' + (f', each {rng}' if rng else '')
        if self.kind in _VECTORS:
            what = {'floats': 'numbers', 'ints': 'integers', 'strings': 'strings'}[self.kind]
            n = f'{self.length} ' if self.length else ''
            return f'list of {n}{what}' + (f', each {rng}' if rng else '')
        return rng or 'any finite number'

    def _problem_item(self, x: Any) -> str | None:
        if self.kind in ('float', 'floats', 'int', 'ints', 'matrix'):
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
        if self.kind == 'mapping':
            if not isinstance(value, Mapping) or not all(isinstance(k, str) and k for k in value):
                return f'must be a {self.allowed()}, got {value!r}'
            return None
        if self.kind == 'matrix':
            rows, cols = self.shape
            if (not isinstance(value, (list, tuple)) or len(value) != rows
                    or not all(isinstance(r, (list, tuple)) and len(r) == cols for r in value)):
                return f'must be {self.allowed()}, got {value!r}'
            for i, row in enumerate(value):
                for j, x in enumerate(row):
                    p = self._problem_item(x)
                    if p:
                        return f'[{i}][{j}] {p}'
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
        if self.kind == 'matrix':
            return tuple(tuple(float(x) * self.scale for x in row) for row in value)
        if self.kind in ('ints', 'strings'):
            return tuple(value)
        if self.kind == 'mapping':
            return copy.deepcopy(dict(value))
        return value

    def from_si(self, value: Any) -> Any:
        """The field's SI value in file units (for checks and documentation)."""
        if value is None:
            return None
        if self.kind == 'float':
            return value / self.scale
        if self.kind == 'floats':
            return tuple(x / self.scale for x in value)
        if self.kind == 'matrix':
            return tuple(tuple(x / self.scale for x in row) for row in value)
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
    if k not in _KINDS or k == 'matrix':
        raise ValueError(f'unknown setting kind {k!r} (a matrix is declared with required())')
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
             shape: tuple[int, int] | None = None, key: str | None = None, gt: float | None = None, ge: float | None = None,
             lt: float | None = None, le: float | None = None, scale: float = 1.0,
             choices: Sequence[str] | None = None, allow_empty: bool = False) -> Any:
    """A dataclass field for a setting without a default: a file must give it (see :func:`setting`;
    ``length`` fixes a vector's length, ``shape`` (rows, columns) a ``'matrix'``'s). Required fields
    come before defaulted ones (or the dataclass is ``kw_only``)."""
    if kind not in _KINDS:
        raise ValueError(f'unknown setting kind {kind!r}')
    if (kind == 'matrix') != (shape is not None):
        raise ValueError(f'setting {key}: a matrix needs a shape, and only a matrix has one')
    spec = Setting(name='', key=key or '', default=None, unit=unit, doc=doc, kind=kind, gt=gt, ge=ge,
                   lt=lt, le=le, scale=scale, length=length, shape=shape, required=True,
                   choices=tuple(choices) if choices else None, allow_empty=allow_empty)
    return field(metadata={_SETTING: spec})


@dataclass(frozen=True)
class Section:
    """A nested configuration at ``key`` (a YAML mapping); ``default`` its value when the file does
    not give it (None: the class's defaults). A class with required values makes the section
    required: the file must give it."""

    name: str
    key: str
    cls: type
    doc: str
    default: Any = None

    @property
    def required(self) -> bool:
        return self.default is None and self.cls.has_required()

    def base(self) -> Any:
        return self.default if self.default is not None else self.cls()


def section(cls: type, key: str, doc: str, default: Any = None) -> Any:
    """A dataclass field holding a nested :class:`Config` read from the YAML mapping ``key``; a key
    the file leaves out keeps its value in ``default`` (an instance; None: the class defaults). A
    section of a class with required values has no default (see :func:`required`)."""
    spec = Section('', key, cls, doc, default)
    if spec.required:
        return field(metadata={_SECTION: spec})
    return field(default_factory=spec.base, metadata={_SECTION: spec})


@dataclass(frozen=True)
class Entries:
    """A YAML mapping from names to one declared value each: a nested :class:`Config` (``cls``) or
    one :class:`Setting` (``item``). The names are free (a file's brake fits, say: at least one) or
    exactly ``names`` (one entry per axle position; with ``optional`` any of them); see
    :meth:`key_pattern` for the tables. With ``listed`` the YAML holds a list instead (shown as
    ``key[]``); an ``optional`` one may be left out or empty."""

    name: str
    key: str
    label: str
    cls: type | None = None
    item: Setting | None = None
    names: tuple[Any, ...] | None = None
    listed: bool = False
    optional: bool = False

    @property
    def required(self) -> bool:
        return not self.optional

    def _one(self, source: str, key: str, value: Any) -> Any:
        if self.cls is not None:
            return self.cls.from_mapping(value, source, prefix=f'{key}.', validate=False)
        return self.item.parse(source, key, value)

    def parse(self, source: str, key: str, value: Any) -> Any:
        """The entries of ``value`` checked and converted (:class:`ConfigError`)."""
        if self.listed:
            if not isinstance(value, list) or not (value or self.optional):
                raise ConfigError(source, key, f'must be a {"" if self.optional else "non-empty "}list of '
                                               f'{self.label}s, got {value!r}')
            return tuple(self._one(source, f'{key}[{i}]', v) for i, v in enumerate(value))
        m = mapping(source, key, value)
        if self.names is not None:
            check_keys(source, f'{key}.', m, set(self.names), set() if self.optional else set(self.names))
        elif not (m or self.optional):
            raise ConfigError(source, key, f'must name at least one {self.label}')
        out: dict[Any, Any] = {}
        for n in ([n for n in self.names if n in m] if self.names is not None else m):
            if self.names is None and not isinstance(n, str):
                raise ConfigError(source, key, f'a {self.label} name must be text, got {n!r}')
            out[n] = self._one(source, f'{key}.{n}', m[n])
        return out

    def _items(self, values: Any) -> Iterator[tuple[str, Any]]:
        if self.listed:
            return ((f'[{i}]', v) for i, v in enumerate(values))
        return ((f'.{n}', v) for n, v in values.items())

    def problems(self, values: Any, source: str, prefix: str) -> None:
        """Raise :class:`ConfigError` for the first entry outside its declaration."""
        for n, v in self._items(values):
            if self.cls is not None:
                v.validate(source, f'{prefix}{self.key}{n}.')
                continue
            p = self.item.problem(self.item.from_si(v))
            if p:
                raise ConfigError(source, f'{prefix}{self.key}{n}', p)

    def to_mapping(self, values: Any) -> Any:
        def one(v: Any) -> Any:
            return v.to_mapping() if self.cls is not None else _plain(self.item.from_si(v))
        if self.listed:
            return [one(v) for v in values]
        return {n: one(v) for n, v in values.items()}

    def key_pattern(self) -> str:
        """How the tables (:mod:`jackknife_ros.common.config_tables`) show the names: ``{steer,drive,trailer}`` when fixed, ``<label>`` when
        free, ``[]`` for a list."""
        if self.listed:
            return '[]'
        if self.names is None or self.optional:
            return f'<{self.label}>'
        return '{' + ','.join(map(str, self.names)) + '}'


def entries(item: Any, key: str | None = None, *, label: str = 'name', names: Sequence[Any] | None = None,
            listed: bool = False, optional: bool = False) -> Any:
    """A dataclass field holding ``dict[name, value]`` read from the YAML mapping ``key`` (default:
    the field name), or with ``listed`` a tuple read from a YAML list; ``item`` is a
    :class:`Config` class (one nested configuration each) or a :func:`required` setting (one value
    each, its unit, bounds and doc). Required unless ``optional`` (then it defaults to empty)."""
    common = dict(names=tuple(names) if names else None, listed=listed, optional=optional)
    if isinstance(item, type) and issubclass(item, Config):
        spec = Entries('', key or '', label, cls=item, **common)
    else:
        spec = Entries('', key or '', label, item=replace(item.metadata[_SETTING], key=''), **common)
    if optional:
        return field(default_factory=tuple if listed else dict, metadata={_ENTRIES: spec})
    return field(metadata={_ENTRIES: spec})


def _plain(v: Any) -> Any:
    """A setting's file value as YAML writes it (lists, not tuples)."""
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


@lru_cache(maxsize=None)        # once per field: every file load asks for the declarations many times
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
    def entries(cls) -> tuple[Entries, ...]:
        return tuple(_resolved(f, _ENTRIES) for f in fields(cls) if _ENTRIES in f.metadata)

    @classmethod
    def declarations(cls) -> Iterator[Setting | Section | Entries]:
        """Every declared field, in declaration order."""
        for f in fields(cls):
            for meta_key in (_SETTING, _SECTION, _ENTRIES):
                if meta_key in f.metadata:
                    yield _resolved(f, meta_key)

    @classmethod
    def has_required(cls) -> bool:
        """Whether a file must give some value of this class (it has no complete default)."""
        return any(spec.required for spec in (*cls.settings(), *cls.sections(), *cls.entries()))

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
        if base is None:
            for s in cls.settings():
                if s.required and s.name not in kw:
                    raise ConfigError(source, prefix + s.key, f'missing required key ({s.doc})')
            for spec in (*cls.sections(), *cls.entries()):
                if spec.required and spec.name not in kw:
                    raise ConfigError(source, prefix + spec.key, 'missing required key')
        kw.update(fixed)
        if 'source' in {f.name for f in fields(cls)} and 'source' not in kw:
            kw['source'] = source
        try:
            cfg = replace(base, **kw) if base is not None else cls(**kw)
        except ConfigError as exc:      # a class that validates itself on construction
            raise ConfigError(source, prefix + exc.key, exc.problem) from None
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
        for e in self.entries():
            e.problems(getattr(self, e.name), src, prefix)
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
        items = [(s.key, s.from_si(getattr(self, s.name))) for s in self.settings()]
        items += [(sec.key, getattr(self, sec.name).to_mapping()) for sec in self.sections()]
        items += [(e.key, e.to_mapping(getattr(self, e.name))) for e in self.entries()]
        return _nest(items)


def _nest(items: Iterable[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, v in items:
        node = out
        *parents, last = key.split('.')
        for p in parents:
            node = node.setdefault(p, {})
        if isinstance(v, dict) and isinstance(node.get(last), dict):
            node[last].update(v)       # a section at a key that also holds dotted settings
        else:
            node[last] = _plain(v)
    return out


def _key_tree(cls: type[Config]) -> dict[str, Any]:
    """Nested dict of YAML keys: leaves are Settings, Sections or Entries."""
    tree: dict[str, Any] = {}
    for s in (*cls.settings(), *cls.sections(), *cls.entries()):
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
            sub = getattr(base, spec.name) if base is not None else spec.default
            kw[spec.name] = spec.cls.from_mapping(v, source, prefix=f'{key}.', validate=False, base=sub)
        elif isinstance(spec, Entries):
            kw[spec.name] = spec.parse(source, key, v)
        else:
            _read_tree(source, f'{key}.', mapping(source, key, v), spec, kw, set(), base)
