# SPDX-License-Identifier: Apache-2.0
"""Sweep and Monte-Carlo axes of an experiment file: seeds, model copies, mismatch draws.

:func:`fcev_bringup.experiment.parse_experiment` crosses these axes with the delay and
gain axes. The keys are those of ``docs/design.md`` ("Experiment files"):

- ``seeds``: an integer, a list of them, or ``{first: F, count: N}`` (F, F+1, ...);
- ``compensation[i].model_copy``: ``{site1: SITE, site2: SITE}`` or a list of them, each
  ``SITE`` ``{preset, file, overrides, scale}`` (``model_based`` only);
- ``compensation[i].mismatch``: ``{draws: N, spread: s, seed: k, site1: [names], site2:
  [names]}``, ``N`` draws of ``scale`` factors, each uniform in ``[1 - s, 1 + s]``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from fcev_common.contract import MODEL_COPY_KINDS

from .errors import CHECKS, ParameterError
from .experiment_types import SITES, CompensatorChoice, SiteConfig

__all__ = [
    'COPY_KEYS',
    'MISMATCH_KEYS',
    'SITE_KEYS',
    'CopyVariant',
    'axis',
    'copy_variants',
    'seed_axis',
    'site_source',
]

#: Keys of a site's parameter source (``site1``, ``site2``).
SITE_KEYS = ('preset', 'file', 'overrides')
#: Keys of a model copy's parameter source (``model_copy.site1``, ``model_copy.site2``).
COPY_KEYS = (*SITE_KEYS, 'scale')
#: Keys of ``compensation[i].mismatch``.
MISMATCH_KEYS = ('draws', 'spread', 'seed', *SITES)
#: Most Monte-Carlo draws of one compensation entry.
MAX_DRAWS = 100_000

#: One model-copy variant of a compensation entry: (run-id part, ``{site: SiteConfig}``).
CopyVariant = tuple[str, dict[str, SiteConfig]]


def axis(value: object, name: str) -> list[Any]:
    """A sweep axis: the list itself, or the single value as a list of one."""
    if isinstance(value, list):
        if not value:
            raise ParameterError(name, value, '-', 'a value or a non-empty list of values')
        return list(value)
    return [value]


def site_source(section: object, name: str, base: Path, keys: tuple[str, ...]) -> SiteConfig:
    """A validated parameter source ``{preset, file, overrides[, scale]}``."""
    d = CHECKS.keys(section, keys, name)
    preset = d.get('preset')
    if preset is not None and not isinstance(preset, str):
        raise ParameterError(f'{name}.preset', preset, '-', 'a preset name (string)')
    file = d.get('file')
    if file is not None:
        path = (base / str(file)).resolve()
        if not path.is_file():
            raise ParameterError(
                f'{name}.file',
                str(file),
                '-',
                f'an existing ROS parameter file (not found: {path})',
            )
        file = str(path)
    overrides = d.get('overrides') or {}
    if not isinstance(overrides, Mapping):
        raise ParameterError(f'{name}.overrides', overrides, '-', 'a mapping {dotted name: value}')
    scale = d.get('scale') or {}
    if not isinstance(scale, Mapping):
        raise ParameterError(f'{name}.scale', scale, '-', 'a mapping {dotted name: factor}')
    factors = {
        str(k): CHECKS.number(v, f'{name}.scale.{k}', '-', 0.0, 100.0, low_open=True)
        for k, v in scale.items()
    }
    return SiteConfig(preset, file, dict(overrides), factors)


def seed_axis(value: object) -> list[int]:
    """The seeds: an integer >= 0, a list of them, or ``{first: F, count: N}``."""
    if isinstance(value, Mapping):
        d = CHECKS.keys(value, ('first', 'count'), 'seeds')
        first = d.get('first', 1)
        count = d.get('count')
        for key, v, low in (('first', first, 0), ('count', count, 1)):
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ParameterError(f'seeds.{key}', v, '-', f'an integer >= {low}')
        return list(range(first, first + count))
    seeds: list[int] = []
    for seed in axis(value, 'seeds'):
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ParameterError(
                'seeds', seed, '-', 'an integer >= 0, a list of them or {first, count}'
            )
        seeds.append(seed)
    return seeds


def _copies(raw: object, name: str, base: Path) -> dict[str, SiteConfig]:
    d = CHECKS.keys(raw, SITES, name)
    return {w: site_source(d[w], f'{name}.{w}', base, COPY_KEYS) for w in SITES if w in d}


def _draws(raw: object, name: str) -> list[dict[str, dict[str, float]]]:
    d = CHECKS.keys(raw, MISMATCH_KEYS, name)
    draws = d.get('draws')
    if isinstance(draws, bool) or not isinstance(draws, int) or not 1 <= draws <= MAX_DRAWS:
        raise ParameterError(f'{name}.draws', draws, '-', f'an integer in [1, {MAX_DRAWS}]')
    spread = CHECKS.number(d.get('spread', 0.1), f'{name}.spread', '-', 0.0, 0.9)
    seed = d.get('seed', 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ParameterError(f'{name}.seed', seed, '-', 'an integer >= 0')
    names: dict[str, list[str]] = {}
    for which in SITES:
        value = d.get(which) or []
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ParameterError(f'{name}.{which}', value, '-', 'a list of dotted parameter names')
        names[which] = list(value)
    if not any(names.values()):
        raise ParameterError(name, dict(d), '-', 'at least one parameter name under site1 or site2')
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(draws):
        out.append(
            {
                w: {n: float(1.0 + spread * rng.uniform(-1.0, 1.0)) for n in names[w]}
                for w in SITES
                if names[w]
            }
        )
    return out


def copy_variants(entry: Mapping[str, Any], kind: str, name: str, base: Path) -> list[CopyVariant]:
    """The model-copy variants of a compensation entry (``[('', {})]`` for exact copies).

    ``model_copy`` (one mapping or a list: an axis) crossed with the ``mismatch`` draws,
    whose factors multiply the ``scale`` of the copy they are drawn for.
    """
    raw = entry.get('model_copy')
    mismatch = entry.get('mismatch')
    if kind not in MODEL_COPY_KINDS:
        for key, value in (('model_copy', raw), ('mismatch', mismatch)):
            if value is not None:
                raise ParameterError(
                    f'{name}.{key}',
                    value,
                    '-',
                    f'absent for compensator {kind} (model copies: {", ".join(MODEL_COPY_KINDS)})',
                )
        return [('', {})]
    if raw is None:
        bases: list[CopyVariant] = [('', {})]
    elif isinstance(raw, list):
        items = axis(raw, f'{name}.model_copy')
        bases = [
            (f'mc{i}', _copies(item, f'{name}.model_copy[{i}]', base))
            for i, item in enumerate(items)
        ]
    else:
        copies = _copies(raw, f'{name}.model_copy', base)
        bases = [(f'mc{CompensatorChoice.copy_hash(copies)}', copies)]
    if mismatch is None:
        return bases
    out: list[CopyVariant] = []
    draws = _draws(mismatch, f'{name}.mismatch')
    for label, copies in bases:
        for k, draw in enumerate(draws):
            variant = dict(copies)
            for which, factors in draw.items():
                variant[which] = variant.get(which, SiteConfig()).under(SiteConfig(scale=factors))
            out.append((f'{label}_m{k}' if label else f'm{k}', variant))
    return out
