# SPDX-License-Identifier: Apache-2.0
"""Parameter checks shared by every package: numbers, choices, keys, dataclass fields, files.

One set of rules for every value a user gives (site parameter files and overrides,
experiment files, compensator and link configurations, command-line options); no
``rclpy`` (the node-side declaration is :mod:`fcev_common.parameters`).

* A number is an ``int`` or ``float`` (or a numpy scalar), not a ``bool``, and finite; an
  integer parameter also takes a whole float (``2.0``) and is returned as an ``int``.
* The allowed values read ``a number in (0, 1]``, ``an integer in [1, 1000]``, ``one of
  none, sliding`` or ``true or false``; the error names the parameter, the value, the
  allowed values and the unit: ``fuel_cell.n_cells = -3: must be an integer in [1, 1000]
  [-]``.
* A mapping with a key that is not allowed names the key and the closest allowed one
  (:func:`difflib.get_close_matches`).
* ROS 2 parameter files (``node: {ros__parameters: {...}}``) are flattened with dots as
  ROS 2 does; the sections ``/**``, ``node`` and ``/node`` are merged in that order.

:class:`Checks` raises the exception types it is built with, so a package that catches
its own errors builds one instance with its subclasses of :mod:`fcev_common.errors`.
Dataclass fields declared with :func:`param` / :func:`text_param` carry their unit, range
and description; :meth:`Checks.fields` validates them, :meth:`Checks.relations` checks
bounds set by other fields, and :func:`field_rows` lists them (for generated parameter
files, README tables and node parameter descriptions). :func:`param_in` takes the range
in the words of the messages, so a parameter table reads as its documentation::

    n_cells: int = param_in(22, '-', 'an integer in [1, 1000]')
    open_circuit_voltage_v: float = param_in(1.037, 'V', 'a number in (0, 2]')

:func:`kernel_from` builds a model's kernel named tuple of floats from validated
parameter sets, taking each kernel field from the parameter of the same name.
"""

from __future__ import annotations

import difflib
import math
import numbers
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import yaml

from fcev_common.errors import ConfigFileError, ParameterError, UnknownParameterError

__all__ = [
    'CHECKS',
    'Checks',
    'RELATIONS',
    'ROS_IGNORED_KEYS',
    'allowed_range',
    'allowed_text',
    'field_rows',
    'flatten',
    'kernel_from',
    'param',
    'param_in',
    'parse_allowed',
    'text_param',
]

#: ROS-level parameters that a parameter file may carry and the models ignore.
ROS_IGNORED_KEYS: tuple[str, ...] = ('use_sim_time',)
#: Relations of :meth:`Checks.relations` and their words in messages.
RELATIONS: Mapping[str, str] = {'>=': 'at least', '>': 'above', '<=': 'at most', '<': 'below'}
#: Node sections of a ROS 2 parameter file, merged in this order (``{node}`` is the node).
_NODE_SECTIONS = ('/**', '{node}', '/{node}')


def _fmt(x: float) -> str:
    """Bound of a range: ``inf``, a whole number without a decimal point, else ``%g``."""
    if math.isinf(x):
        return 'inf' if x > 0 else '-inf'
    if float(x).is_integer() and abs(x) < 1e16:
        return str(int(x))
    return f'{x:g}'


def allowed_range(
    low: float = -math.inf,
    high: float = math.inf,
    *,
    low_open: bool = False,
    high_open: bool = False,
    integer: bool = False,
) -> str:
    """Allowed range in words, e.g. ``a number in (0, 1]`` or ``an integer in [1, 1000]``.

    An infinite bound is open; with both bounds infinite the text is ``a finite number``.
    """
    kind = 'an integer' if integer else 'a number'
    if math.isinf(low) and math.isinf(high):
        return 'a finite integer' if integer else 'a finite number'
    left = '(' if low_open or math.isinf(low) else '['
    right = ')' if high_open or math.isinf(high) else ']'
    return f'{kind} in {left}{_fmt(low)}, {_fmt(high)}{right}'


_ALLOWED = re.compile(r'(a number|an integer) in ([\[(])([^,\s]+), ([^\]\)\s]+)([\])])')


def parse_allowed(allowed: str) -> dict[str, Any]:
    """Range of :func:`allowed_range`'s words: ``low``, ``high``, the open sides, integer.

    ``'a number in (0, 1e6]'`` gives ``{'low': 0.0, 'high': 1e6, 'low_open': True,
    'high_open': False, 'integer': False}``; an infinite bound (``inf``) is open.

    Raises
    ------
    ValueError
        ``allowed`` is not ``a number in`` / ``an integer in`` an interval.
    """
    match = _ALLOWED.fullmatch(allowed)
    if match is None:
        raise ValueError(
            f'{allowed!r}: expected e.g. "a number in (0, 1]" or "an integer in [1, 9]"'
        )
    kind, left, low, high, right = match.groups()
    integer = kind == 'an integer'
    bounds = [float(x) for x in (low, high)]
    if integer:
        bounds = [int(x) if math.isfinite(x) else x for x in bounds]
    return {
        'low': bounds[0],
        'high': bounds[1],
        'low_open': left == '(',
        'high_open': right == ')',
        'integer': integer,
    }


def allowed_text(meta: Mapping[str, Any]) -> str:
    """Allowed values of a field declared with :func:`param` or :func:`text_param`."""
    if meta.get('text'):
        return 'non-empty string'
    return allowed_range(
        meta['low'],
        meta['high'],
        low_open=meta['low_open'],
        high_open=meta['high_open'],
        integer=meta['integer'],
    )


def param(
    default: float | int,
    unit: str,
    low: float,
    high: float,
    doc: str = '',
    *,
    integer: bool = False,
    low_open: bool = False,
    high_open: bool = False,
) -> Any:
    """Declare a numeric, range-checked dataclass field (checked by :meth:`Checks.fields`).

    Parameters
    ----------
    default : float or int
        Default value in the unit ``unit``.
    unit : str
        Unit, ``-`` for dimensionless.
    low, high : float
        Bounds of the allowed range (``math.inf`` for unbounded).
    doc : str
        One-line description with the source of the default (empty: the class docstring
        describes the field, see :func:`field_rows`).
    integer : bool
        The value must be a whole number; it is stored as an ``int``.
    low_open, high_open : bool
        Exclude the bound from the range.
    """
    meta = {
        'unit': unit,
        'low': low,
        'high': high,
        'doc': doc,
        'integer': integer,
        'low_open': low_open,
        'high_open': high_open,
    }
    return field(default=default, metadata=meta)


def param_in(default: float | int, unit: str, allowed: str, doc: str = '') -> Any:
    """Declare a numeric field with its range in words: ``param_in(1.037, 'V', 'a number in
    (0, 2]')`` is ``param(1.037, 'V', 0.0, 2.0, low_open=True)`` (see :func:`parse_allowed`).
    """
    return param(default, unit, doc=doc, **parse_allowed(allowed))


def text_param(default: str, doc: str) -> Any:
    """Declare a non-empty string field (a name or a file path)."""
    return field(default=default, metadata={'unit': '-', 'doc': doc, 'text': True})


def flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Flatten nested mappings with dots, as ROS 2 does for parameter files.

    ``{"fuel_cell": {"n_cells": 22}}`` gives ``{"fuel_cell.n_cells": 22}``.
    """
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}.{key}' if prefix else str(key)
        if isinstance(value, Mapping):
            flat.update(flatten(value, name))
        else:
            flat[name] = value
    return flat


def _attribute_docs(cls: type) -> dict[str, str]:
    """First description line of each attribute in a numpy-style class docstring."""
    docs: dict[str, str] = {}
    lines = (cls.__doc__ or '').splitlines()
    for i, line in enumerate(lines[:-1]):
        head = line.strip()
        if ' : ' in head and lines[i + 1].startswith(' ' * 8):
            for name in head.split(' : ')[0].split(','):
                docs[name.strip()] = lines[i + 1].strip()
    return docs


def field_rows(cls: type, section: str) -> list[tuple[str, Any, str, str, str]]:
    """Rows ``(dotted name, default, unit, allowed, description)`` of a dataclass's fields.

    Only fields declared with :func:`param` or :func:`text_param` are listed. A field
    declared without ``doc`` takes the first line of its entry in the class docstring
    (numpy style, ``name : type`` then the indented description), else its name.
    """
    docs = _attribute_docs(cls)
    rows = []
    for f in fields(cls):
        meta = f.metadata
        if 'unit' not in meta:
            continue
        name = f'{section}.{f.name}' if section else f.name
        default = f.default if f.default is not MISSING else None
        doc = meta['doc'] or docs.get(f.name, f.name.replace('_', ' '))
        rows.append((name, default, meta['unit'], allowed_text(meta), doc))
    return rows


_Kernel = TypeVar('_Kernel')


def kernel_from(kernel: type[_Kernel], *sources: Any, **given: float) -> _Kernel:
    """Kernel named tuple whose fields are all ``float``, from validated parameter sets.

    Each field of ``kernel`` is, as a ``float``: the keyword argument of its name if
    given (a derived value), else the attribute (field or property) of that name of the
    first source that has it. A source ``(prefix, obj)`` supplies the field
    ``prefix + name`` from ``obj.name`` (``('fc_', fuel_cell)``: ``fc_min_power_w`` is
    ``fuel_cell.min_power_w``).

    Raises
    ------
    TypeError
        A field that no source has and that is not given, or a keyword that is not a field.
    """
    names = kernel._fields  # type: ignore[attr-defined]
    extra = set(given) - set(names)
    if extra:
        raise TypeError(f'{kernel.__name__} has no field {sorted(extra)[0]!r}')
    pairs = [s if isinstance(s, tuple) else ('', s) for s in sources]
    values = {}
    for name in names:
        if name in given:
            values[name] = float(given[name])
            continue
        for prefix, obj in pairs:
            attr = name[len(prefix) :]
            if name.startswith(prefix) and hasattr(obj, attr):
                values[name] = float(getattr(obj, attr))
                break
        else:
            raise TypeError(f'{kernel.__name__}.{name}: no parameter of that name and none given')
    return kernel(**values)


@dataclass(frozen=True)
class Checks:
    """The checks of :mod:`fcev_common.checks`, raising a package's exception types.

    Attributes
    ----------
    parameter : type
        Raised for a bad value (a subclass of :class:`fcev_common.errors.ParameterError`).
    unknown : type
        Raised for an unknown parameter name (:class:`~fcev_common.errors.UnknownParameterError`).
    config_file : type
        Raised for an unreadable parameter file (:class:`~fcev_common.errors.ConfigFileError`).
    owner : str
        Whose parameters, in messages (``site-1``); empty for none.
    """

    parameter: type[ParameterError] = ParameterError
    unknown: type[UnknownParameterError] = UnknownParameterError
    config_file: type[ConfigFileError] = ConfigFileError
    owner: str = ''

    # ------------------------------------------------------------------ single values
    def number(
        self,
        value: object,
        name: str,
        unit: str,
        low: float = -math.inf,
        high: float = math.inf,
        *,
        low_open: bool = False,
        high_open: bool = False,
        integer: bool = False,
        why: str = '',
    ) -> Any:
        """``value`` as a ``float`` (``int`` if ``integer``), checked against the range.

        ``why`` says where a bound comes from, after the range in the message (``a number
        in [0, 6000) (below fuel_cell.rated_power_w)``).

        Raises
        ------
        ParameterError
            ``value`` is not a finite number (a whole number if ``integer``) in the range.
        """
        bad = isinstance(value, bool) or not isinstance(value, numbers.Real)
        if not bad:
            x = float(value)
            bad = not math.isfinite(x) or (integer and not x.is_integer())
            too_low = x <= low if low_open else x < low
            too_high = x >= high if high_open else x > high
            bad = bad or too_low or too_high
        if bad:
            allowed = allowed_range(
                low, high, low_open=low_open, high_open=high_open, integer=integer
            )
            raise self.parameter(name, value, unit, f'{allowed} ({why})' if why else allowed)
        return int(x) if integer else x

    def choice(self, value: object, name: str, choices: Sequence[Any], unit: str = '-') -> Any:
        """``value`` if it is one of ``choices``, else :attr:`parameter` naming them."""
        if value not in choices:
            raise self.parameter(name, value, unit, 'one of ' + ', '.join(map(str, choices)))
        return value

    def flag(self, value: object, name: str) -> bool:
        """``value`` as a ``bool``; only ``true`` / ``false`` (Python or numpy booleans)."""
        if not isinstance(value, (bool, np.bool_)):
            raise self.parameter(name, value, '-', 'true or false')
        return bool(value)

    def text(self, value: object, name: str) -> str:
        """``value`` if it is a non-empty string (a name or a path)."""
        if not isinstance(value, str) or not value.strip():
            raise self.parameter(name, value, '-', 'a non-empty string')
        return value

    def keys(self, section: object, allowed: Sequence[str], name: str) -> Mapping[str, Any]:
        """``section`` if it is a mapping whose keys are all ``allowed`` (``None``: empty).

        Raises
        ------
        ParameterError
            Not a mapping, or a key that is not allowed (named, with the closest allowed
            key when there is one).
        """
        if section is None:
            return {}
        listed = ', '.join(allowed)
        if not isinstance(section, Mapping):
            raise self.parameter(name, section, '-', f'a mapping with the keys {listed}')
        for key in section:
            if key not in allowed:
                where = f'{name}.{key}' if name else str(key)
                close = difflib.get_close_matches(str(key), list(allowed), n=1)
                hint = f'; did you mean {close[0]}?' if close else ''
                raise self.parameter(
                    where,
                    section[key],
                    '-',
                    f'one of the keys {listed} (unknown key {key!r}{hint})',
                )
        return section

    # ------------------------------------------------------------------ dataclasses
    def fields(self, obj: Any, section: str) -> None:
        """Check and normalise every :func:`param` / :func:`text_param` field in place.

        Parameters
        ----------
        obj : dataclass instance
            Instance being initialised (called from ``__post_init__``; frozen is fine).
        section : str
            Dotted prefix of the fields in parameter files (``""`` for the top level).
        """
        for f in fields(obj):
            meta = f.metadata
            if 'unit' not in meta:
                continue
            name = f'{section}.{f.name}' if section else f.name
            value = getattr(obj, f.name)
            if meta.get('text'):
                self.text(value, name)
                continue
            checked = self.number(
                value,
                name,
                meta['unit'],
                meta['low'],
                meta['high'],
                low_open=meta['low_open'],
                high_open=meta['high_open'],
                integer=meta['integer'],
            )
            object.__setattr__(obj, f.name, checked)

    def declared(
        self,
        config: type,
        values: Mapping[str, Any],
        key: str,
        section: str,
        default: Any = None,
        *,
        why: str = '',
        **narrower: bool,
    ) -> Any:
        """``values[key]`` checked against the range ``config`` declares for its field ``key``.

        For configurations read from a mapping whose fields depend on a choice (a link's
        jitter distribution): the dataclass ``config`` declares each field once with
        :func:`param_in`, and each use reads its value here.

        Parameters
        ----------
        config : type
            Dataclass whose field ``key`` is declared with :func:`param` / :func:`param_in`.
        values : mapping
            The given configuration.
        key : str
            Field name.
        section : str
            Dotted name of the configuration in messages (``link.jitter``).
        default : float, optional
            Value when ``key`` is absent or ``None``; without one the key is required
            (the message says ``(required)``).
        why : str
            Where the range comes from, after it in the message.
        **narrower : bool
            ``low_open=True`` / ``high_open=True``: exclude a bound for this use.
        """
        meta = next(f.metadata for f in fields(config) if f.name == key)
        value = values.get(key)
        if value is None and default is not None:
            return default
        return self.number(
            value,
            f'{section}.{key}',
            meta['unit'],
            meta['low'],
            meta['high'],
            low_open=narrower.get('low_open', meta['low_open']),
            high_open=narrower.get('high_open', meta['high_open']),
            integer=meta['integer'],
            why=why or ('required' if value is None else ''),
        )

    def relations(self, obj: Any, section: str, rules: Iterable[tuple[str, str, str]]) -> None:
        """Check :func:`param` fields against other fields of the same dataclass.

        Parameters
        ----------
        obj : dataclass instance
            Instance whose fields :meth:`fields` has checked.
        section : str
            Dotted prefix of the fields in parameter files.
        rules : iterable of (str, str, str)
            ``(field, relation, other field)`` with a relation of :data:`RELATIONS`:
            ``('peak_power_w', '>=', 'rated_power_w')``. The value of the other field
            replaces the bound of the field's declared range on that side; the message
            states the range and the rule (``a number in [6000, 1000000] (at least
            fuel_cell.rated_power_w)``).
        """
        declared = {f.name: f.metadata for f in fields(obj)}
        prefix = f'{section}.' if section else ''
        for name, relation, other in rules:
            word, meta, bound = RELATIONS[relation], declared[name], getattr(obj, other)
            low, high = meta['low'], meta['high']
            low_open, high_open = meta['low_open'], meta['high_open']
            if relation in ('>=', '>'):
                low, low_open = bound, relation == '>'
            else:
                high, high_open = bound, relation == '<'
            self.number(
                getattr(obj, name),
                prefix + name,
                meta['unit'],
                low,
                high,
                low_open=low_open,
                high_open=high_open,
                integer=meta['integer'],
                why=f'{word} {prefix}{other}',
            )

    def parameter_set(self, section: str, *rules: tuple[str, str, str]) -> Callable[[type], type]:
        """Class decorator: a frozen dataclass of parameters, checked on construction.

        The class body is the parameter table (fields declared with :func:`param_in`,
        :func:`param` or :func:`text_param`); ``__post_init__`` runs :meth:`fields` for
        ``section``, :meth:`relations` with ``rules``, then the class's ``validate()``
        method if it has one (a rule the table cannot state).

        Example::

            @CHECKS.parameter_set('motor', ('peak_power_w', '>=', 'rated_power_w'))
            class MotorParams:
                rated_power_w: float = param_in(8000.0, 'W', 'a number in (0, 1e6]')
                peak_power_w: float = param_in(25000.0, 'W', 'a number in (0, 1e6]')
        """

        def check(obj: Any) -> None:
            self.fields(obj, section)
            self.relations(obj, section, rules)
            validate = getattr(obj, 'validate', None)
            if validate is not None:
                validate()

        def decorate(cls: type) -> type:
            cls.__post_init__ = check  # type: ignore[attr-defined]
            return dataclass(frozen=True)(cls)

        return decorate

    # ------------------------------------------------------------------ names and files
    def known(self, names: Iterable[str], known: Iterable[str], source: str) -> None:
        """Raise :attr:`unknown` for the first of ``names`` not in ``known``.

        The ROS-level keys :data:`ROS_IGNORED_KEYS` count as known.
        """
        known = list(known)
        known_set = set(known) | set(ROS_IGNORED_KEYS)
        for name in names:
            if name not in known_set:
                close = difflib.get_close_matches(str(name), known, n=1)
                raise self.unknown(str(name), source, close[0] if close else None, self.owner)

    def values(
        self, tree: Mapping[str, Any], known: Iterable[str], source: str = 'overrides'
    ) -> dict[str, Any]:
        """Flattened ``tree`` (nested or dotted names) without :data:`ROS_IGNORED_KEYS`.

        Raises :attr:`unknown` for a name not in ``known``.
        """
        flat = flatten(tree)
        self.known(flat, known, source)
        return {k: v for k, v in flat.items() if k not in ROS_IGNORED_KEYS}

    def parameter_file(
        self, path: str | Path, node: str, known: Iterable[str] | None = None
    ) -> dict[str, Any]:
        """Flattened parameters of one node from a ROS 2 parameter file.

        Parameters
        ----------
        path : str or Path
            YAML file in the layout ``{node: {ros__parameters: {...}}}``; the sections
            ``/**``, ``node`` and ``/node`` are merged in that order, other nodes' are
            ignored (one file can configure the whole graph).
        node : str
            Node name (``site1``).
        known : iterable of str, optional
            Every parameter name; a name in the file not among them raises :attr:`unknown`.

        Returns
        -------
        dict
            ``{dotted name: value}`` without :data:`ROS_IGNORED_KEYS`.

        Raises
        ------
        ConfigFileError
            The file cannot be read, is not YAML or has no section for the node.
        """
        path = Path(path)
        what = f'{self.owner} parameter file' if self.owner else 'parameter file'
        try:
            text = path.read_text(encoding='utf-8')
        except OSError as exc:
            raise self.config_file(f'{path}: cannot read {what} ({exc.strerror})') from None
        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            mark = getattr(exc, 'problem_mark', None)
            where = f'{path}:{mark.line + 1}' if mark is not None else str(path)
            raise self.config_file(f'{where}: not valid YAML') from None
        layout = f"'{node}: {{ros__parameters: ...}}'"
        if not isinstance(doc, Mapping):
            raise self.config_file(f'{path}: expected a mapping {layout}')
        flat: dict[str, Any] = {}
        found = False
        for key in (k.format(node=node) for k in _NODE_SECTIONS):
            section = doc.get(key)
            if section is None:
                continue
            if not isinstance(section, Mapping) or not isinstance(
                section.get('ros__parameters'), Mapping
            ):
                raise self.config_file(f"{path}: section '{key}' has no 'ros__parameters' mapping")
            flat.update(flatten(section['ros__parameters']))
            found = True
        if not found:
            raise self.config_file(f"{path}: no '{node}' section (expected {layout})")
        if known is not None:
            self.known(flat, known, str(path))
        return {k: v for k, v in flat.items() if k not in ROS_IGNORED_KEYS}


#: Checks raising the base exceptions of :mod:`fcev_common.errors`.
CHECKS = Checks()
