# SPDX-License-Identifier: Apache-2.0
"""The study's published Tables 5-15: the file that holds them, read and validated.

Layout of the file in :func:`load_study`; what the cells mean and how they are compared
with ours in :mod:`fcev_analysis.study`. The constants here are facts of the study's
tables: its cycle, the energy quantities, the columns of the pairs; the hydrogen units it
may print are those of :mod:`fcev_analysis.study_hydrogen`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml

from .errors import StudyFileError
from .runs import SIGNALS
from .study_hydrogen import HYDROGEN_G_PER_UNIT

if TYPE_CHECKING:
    from collections.abc import Mapping

__all__ = [
    'ENERGY_QUANTITIES',
    'PAIR_COLUMNS',
    'STUDY_CYCLE_S',
    'StudyTables',
    'load_study',
    'parse_group',
]

#: Length of the study's drive cycle (WLTP, the WLTC class 3b of 1800 s) [s].
STUDY_CYCLE_S = 1800.0

#: Tables 13-15: file key -> (quantity, the EnergyRow field of our value).
ENERGY_QUANTITIES = {
    'hydrogen': ('hydrogen', 'hydrogen_g'),
    'fuel_cell_energy_kj': ('fuel cell energy', 'fuel_cell_energy_kj'),
    'battery_energy_kj': ('battery energy', 'battery_energy_kj'),
}

#: Columns of Tables 9-12, in the file's order.
PAIR_COLUMNS = ('mean difference', 'standard error', 'p')
_TOP_KEYS = (
    'delays_ms',
    'lambdas_per_s',
    'p_n',
    'transparency_lambda_per_s',
    'transparency',
    'hydrogen_published_unit',
    *ENERGY_QUANTITIES,
)
_GROUP = re.compile(r'^(\d+(?:\.\d+)?)ms(_obs)?$')


def parse_group(name: str) -> tuple[float, bool] | None:
    """``(delay [ms], with observer)`` of a group ``0ms``, ``Nms`` or ``Nms_obs``, else None."""
    match = _GROUP.match(name)
    return (float(match.group(1)), bool(match.group(2))) if match else None


@dataclass(frozen=True)
class StudyTables:
    """The study's Tables 5-15 as read from its file (layout in :func:`load_study`)."""

    path: Path
    delays_ms: tuple[float, ...]
    lambdas: tuple[float, ...]
    p_n: Mapping[str, np.ndarray]
    transparency_lambda: float
    transparency: Mapping[str, Mapping[str, tuple[float, float, float]]]
    hydrogen_unit: str
    energy: Mapping[str, np.ndarray]

    @property
    def groups(self) -> tuple[str, ...]:
        """The group names of Tables 9-12, in order of first appearance."""
        names = [
            g for pairs in self.transparency.values() for pair in pairs for g in pair.split('-')
        ]
        return tuple(dict.fromkeys(names))

    @property
    def n_cells(self) -> int:
        """Number of cells of Tables 5-15."""
        pn = sum(m.size for m in self.p_n.values())
        pairs = sum(len(p) for p in self.transparency.values()) * len(PAIR_COLUMNS)
        return pn + pairs + sum(m.size for m in self.energy.values())


def _number(path: Path, key: str, value: object, low: float = -math.inf) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(value)
        or value < low
    ):
        bound = '' if low == -math.inf else f' >= {low:g}'
        raise StudyFileError(str(path), f'{key} = {value!r}: must be a finite number{bound}')
    return float(value)


def _matrix(path: Path, key: str, value: object, rows: int, cols: int, what: str) -> np.ndarray:
    shape = f'a list of {rows} rows ({what}) of {cols} numbers (one per delay)'
    if not isinstance(value, list) or len(value) != rows:
        raise StudyFileError(str(path), f'{key}: must be {shape}, got {value!r}')
    out = np.empty((rows, cols))
    for i, row in enumerate(value):
        if not isinstance(row, list) or len(row) != cols:
            raise StudyFileError(
                str(path),
                f'{key}[{i}]: must be a list of {cols} numbers (one per delay), got {row!r}',
            )
        for j, x in enumerate(row):
            out[i, j] = _number(path, f'{key}[{i}][{j}]', x, 0.0)
    return out


def _signals(path: Path, key: str, value: object) -> dict[str, object]:
    if not isinstance(value, dict) or set(value) != set(SIGNALS):
        got = sorted(value) if isinstance(value, dict) else value
        raise StudyFileError(
            str(path), f'{key}: must map each of {", ".join(SIGNALS)} to its table, got {got!r}'
        )
    return {s: value[s] for s in SIGNALS}


def load_study(path: str | Path) -> StudyTables:
    """Read and validate the study's file.

    Layout (YAML)::

        delays_ms: [250, 400, 500]            # columns of Tables 5-8 and 13-15 [ms]
        lambdas_per_s: [0.5, 1.0, 1.5]        # rows of Tables 5-8 [1/s]
        p_n: {vehicle_speed: [[...], ...], fuel_cell_power: ..., battery_power: ...,
              motor_torque: ...}              # one row per lambda, one value per delay
        transparency_lambda_per_s: 0.5        # observer gain of Tables 9-12 [1/s]
        transparency:                         # per signal, pair "A-B" -> [mean difference,
          vehicle_speed: {0ms-250ms: [0.00092, 0.03336, 1.0], ...}  # standard error, p]
        hydrogen_published_unit: gal          # g, kg or gal
        hydrogen: [[...], ...]                # rows: no observer, then one per lambda
        fuel_cell_energy_kj: [[...], ...]
        battery_energy_kj: [[...], ...]

    Group names of the pairs: ``0ms`` (no delay), ``Nms`` (N ms without observer),
    ``Nms_obs`` (N ms with the observer); N = 0 or one of ``delays_ms``.

    Raises
    ------
    StudyFileError
        The file is missing, cannot be parsed, or a key is missing, unknown or of the
        wrong shape (the message names the file and the key).
    """
    path = Path(path)
    if not path.is_file():
        raise StudyFileError(str(path), 'does not exist')
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise StudyFileError(str(path), f'cannot be parsed: {err}'.replace('\n', ' ')) from None
    if not isinstance(data, dict):
        raise StudyFileError(str(path), f'must be a mapping with the keys {", ".join(_TOP_KEYS)}')
    for key in _TOP_KEYS:
        if key not in data:
            raise StudyFileError(str(path), f'{key}: missing')
    unknown = sorted(set(data) - set(_TOP_KEYS))
    if unknown:
        raise StudyFileError(str(path), f'{unknown[0]}: unknown key (keys: {", ".join(_TOP_KEYS)})')
    axes = {}
    for key in ('delays_ms', 'lambdas_per_s'):
        value = data[key]
        if not isinstance(value, list) or not value:
            raise StudyFileError(str(path), f'{key}: must be a non-empty list of numbers > 0')
        nums = [_number(path, f'{key}[{i}]', x, 0.0) for i, x in enumerate(value)]
        if 0.0 in nums or nums != sorted(set(nums)):
            raise StudyFileError(str(path), f'{key} = {value!r}: must be increasing numbers > 0')
        axes[key] = tuple(nums)
    delays, lambdas = axes['delays_ms'], axes['lambdas_per_s']
    p_n = {
        s: _matrix(path, f'p_n.{s}', m, len(lambdas), len(delays), 'one per lambda')
        for s, m in _signals(path, 'p_n', data['p_n']).items()
    }
    lam_t = _number(path, 'transparency_lambda_per_s', data['transparency_lambda_per_s'], 0.0)
    transparency: dict[str, dict[str, tuple[float, float, float]]] = {}
    for signal, pairs in _signals(path, 'transparency', data['transparency']).items():
        key = f'transparency.{signal}'
        if not isinstance(pairs, dict) or not pairs:
            raise StudyFileError(
                str(path), f'{key}: must map pairs "A-B" to [mean difference, standard error, p]'
            )
        transparency[signal] = {}
        for pair, cells in pairs.items():
            names = str(pair).split('-')
            parsed = [parse_group(g) for g in names]
            bad = [
                g
                for g, x in zip(names, parsed, strict=True)
                if x is None or x[0] not in (0.0, *delays)
            ]
            if len(names) != 2 or bad or names[0] == names[1]:
                raise StudyFileError(
                    str(path),
                    f'{key}.{pair}: must name two different groups '
                    '"0ms", "Nms" or "Nms_obs" with N in delays_ms',
                )
            if not isinstance(cells, list) or len(cells) != len(PAIR_COLUMNS):
                raise StudyFileError(
                    str(path),
                    f'{key}.{pair}: must be [mean difference, standard error, p], got {cells!r}',
                )
            diff = _number(path, f'{key}.{pair}[0]', cells[0])
            se = _number(path, f'{key}.{pair}[1]', cells[1], 0.0)
            p = _number(path, f'{key}.{pair}[2]', cells[2], 0.0)
            if p > 1:
                raise StudyFileError(
                    str(path), f'{key}.{pair}[2] = {p!r}: must be a p value in [0, 1]'
                )
            transparency[signal][str(pair)] = (diff, se, p)
    unit = data['hydrogen_published_unit']
    if unit not in HYDROGEN_G_PER_UNIT:
        raise StudyFileError(
            str(path),
            f'hydrogen_published_unit = {unit!r}: must be one of {", ".join(HYDROGEN_G_PER_UNIT)}',
        )
    energy = {
        key: _matrix(
            path, key, data[key], 1 + len(lambdas), len(delays), 'no observer, then one per lambda'
        )
        for key in ENERGY_QUANTITIES
    }
    return StudyTables(path, delays, lambdas, p_n, lam_t, transparency, unit, energy)
