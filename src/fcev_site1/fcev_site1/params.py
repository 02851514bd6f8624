"""Parameter machinery of site 1: range-checked dataclass fields and ROS parameter files.

Every site-1 parameter set is a frozen dataclass whose fields are declared with
:func:`param`. The field metadata carries the unit, the allowed range and a one-line
description, so one declaration drives validation (:func:`validate_fields`), the
generated parameter file (:func:`parameter_file_text`) and the README table.

Parameter files use the ROS 2 parameter-file layout::

    site1:
      ros__parameters:
        ambient_temperature_k: 298.15
        fuel_cell:
          n_cells: 22

Nested mappings are flattened with dots (``fuel_cell.n_cells``) exactly as ROS 2
does, so the same file configures the offline engine and the site-1 node.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import MISSING, field, fields
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml

from .errors import ConfigFileError, ParameterError, UnknownParameterError

__all__ = [
    "param",
    "text_param",
    "validate_fields",
    "flatten",
    "read_ros_parameter_file",
    "check_known",
    "field_docs",
    "allowed_text",
    "ROS_IGNORED_KEYS",
]

#: ROS-level parameters that a site-1 parameter file may carry and the models ignore.
ROS_IGNORED_KEYS: tuple[str, ...] = ("use_sim_time",)


def param(
    default: float | int,
    unit: str,
    low: float,
    high: float,
    doc: str,
    *,
    integer: bool = False,
    low_open: bool = False,
    high_open: bool = False,
) -> Any:
    """Declare a numeric, range-checked dataclass field.

    Parameters
    ----------
    default : float or int
        Default value in the unit ``unit``.
    unit : str
        Unit, ``-`` for dimensionless.
    low, high : float
        Bounds of the allowed range (``math.inf`` for unbounded).
    doc : str
        One-line description with the source of the default.
    integer : bool
        The value must be an integer.
    low_open, high_open : bool
        Exclude the bound from the range.
    """
    meta = {
        "unit": unit,
        "low": low,
        "high": high,
        "doc": doc,
        "integer": integer,
        "low_open": low_open,
        "high_open": high_open,
    }
    return field(default=default, metadata=meta)


def text_param(default: str, doc: str) -> Any:
    """Declare a non-empty string field (a name or a file path)."""
    return field(default=default, metadata={"unit": "-", "doc": doc, "text": True})


def _fmt(x: float) -> str:
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if float(x).is_integer():
        return str(int(x))
    return f"{x:g}"


def allowed_text(meta: Mapping[str, Any]) -> str:
    """Human-readable allowed range of a field, e.g. ``an integer in [1, 1000]``."""
    kind = "an integer" if meta["integer"] else "a number"
    lb = "(" if meta["low_open"] else "["
    hb = ")" if meta["high_open"] else "]"
    return f"{kind} in {lb}{_fmt(meta['low'])}, {_fmt(meta['high'])}{hb}"


def _check_number(name: str, value: object, meta: Mapping[str, Any]) -> float | int:
    unit = meta["unit"]
    allowed = allowed_text(meta)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name, value, unit, allowed)
    if meta["integer"]:
        if isinstance(value, float) and not value.is_integer():
            raise ParameterError(name, value, unit, allowed)
        checked: float | int = int(value)
    else:
        checked = float(value)
    if not math.isfinite(checked):
        raise ParameterError(name, value, unit, allowed)
    low, high = meta["low"], meta["high"]
    too_low = checked <= low if meta["low_open"] else checked < low
    too_high = checked >= high if meta["high_open"] else checked > high
    if too_low or too_high:
        raise ParameterError(name, value, unit, allowed)
    return checked


def validate_fields(obj: Any, section: str) -> None:
    """Check and normalise every :func:`param` field of a frozen dataclass in place.

    Parameters
    ----------
    obj : dataclass instance
        Instance being initialised (called from ``__post_init__``).
    section : str
        Dotted prefix of the fields in parameter files (``""`` for top level).

    Raises
    ------
    ParameterError
        If a value has the wrong type or lies outside its range.
    """
    for f in fields(obj):
        meta = f.metadata
        if "unit" not in meta:
            continue
        name = f"{section}.{f.name}" if section else f.name
        value = getattr(obj, f.name)
        if meta.get("text"):
            if not isinstance(value, str) or not value.strip():
                raise ParameterError(name, value, "-", "a non-empty string")
            continue
        object.__setattr__(obj, f.name, _check_number(name, value, meta))


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested mappings with dots, as ROS 2 does for parameter files.

    Parameters
    ----------
    tree : mapping
        Nested parameters, e.g. ``{"fuel_cell": {"n_cells": 22}}``.
    prefix : str
        Prefix of the keys (used by the recursion).

    Returns
    -------
    dict
        ``{"fuel_cell.n_cells": 22}``.
    """
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            flat.update(flatten(value, name))
        else:
            flat[name] = value
    return flat


def read_ros_parameter_file(path: str | Path, node: str) -> dict[str, Any]:
    """Read the parameters of one node from a ROS 2 parameter file.

    Parameters
    ----------
    path : str or Path
        YAML file in the ROS 2 layout ``{node: {ros__parameters: {...}}}``. The node
        key may also be written ``/node`` or be the wildcard ``/**``.
    node : str
        Node name (``site1``).

    Returns
    -------
    dict
        Flattened parameters (dotted names).

    Raises
    ------
    ConfigFileError
        If the file cannot be read, is not YAML or has no section for the node.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigFileError(f"{path}: cannot read parameter file ({exc.strerror})") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else str(path)
        raise ConfigFileError(f"{where}: not valid YAML") from None
    if not isinstance(doc, Mapping):
        raise ConfigFileError(f"{path}: expected a mapping '{node}: {{ros__parameters: ...}}'")
    flat: dict[str, Any] = {}
    found = False
    for key in ("/**", node, f"/{node}"):
        section = doc.get(key)
        if section is None:
            continue
        if not isinstance(section, Mapping) or not isinstance(
            section.get("ros__parameters"), Mapping
        ):
            raise ConfigFileError(f"{path}: section '{key}' has no 'ros__parameters' mapping")
        flat.update(flatten(section["ros__parameters"]))
        found = True
    if not found:
        raise ConfigFileError(
            f"{path}: no '{node}' section (expected '{node}: {{ros__parameters: ...}}')"
        )
    return flat


def check_known(names: Iterable[str], known: Iterable[str], source: str) -> None:
    """Raise :class:`UnknownParameterError` for the first name not in ``known``.

    Parameters
    ----------
    names : iterable of str
        Dotted names to check.
    known : iterable of str
        Dotted names of every site-1 parameter.
    source : str
        Where the names came from, for the message.
    """
    known = list(known)
    known_set = set(known) | set(ROS_IGNORED_KEYS)
    for name in names:
        if name not in known_set:
            close = difflib.get_close_matches(name, known, n=1)
            raise UnknownParameterError(name, source, close[0] if close else None)


def field_docs(cls: type, section: str) -> list[tuple[str, Any, str, str, str]]:
    """Rows ``(dotted name, default, unit, allowed range, description)`` of a dataclass."""
    rows = []
    for f in fields(cls):
        meta = f.metadata
        if "unit" not in meta:
            continue
        name = f"{section}.{f.name}" if section else f.name
        default = f.default if f.default is not MISSING else None
        allowed = "non-empty string" if meta.get("text") else allowed_text(meta)
        rows.append((name, default, meta["unit"], allowed, meta["doc"]))
    return rows

