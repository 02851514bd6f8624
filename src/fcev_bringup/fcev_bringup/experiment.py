# SPDX-License-Identifier: Apache-2.0
"""Experiment files: what to run, validated and expanded into runs.

An experiment file is YAML::

    name: paper
    cycle: {name: wltc_class3b}          # or {file: my_cycle.csv}; start_s / end_s cut a segment
    step_s: 0.01                         # engine step dt [s]
    recording_period_s: 0.1              # bag period of the state topics [s]
    diagnostics_period_s: 1.0            # /diagnostics and /link/statistics period [s]
    site1: {preset: default, file: null, overrides: {}}
    site2: {preset: default, file: null, overrides: {}}
    link:                                # keys of both directions ...
      model: constant
      delay_s: [0.0, 0.25, 0.4, 0.5]     # a list is a sweep axis (same delay both ways)
      site1_to_site2: {}                 # ... and per-direction keys (win over the shared ones)
      site2_to_site1: {}
    compensation:                        # one entry per compensator variant
      - {compensator: none}
      - {compensator: sliding, lambda: [0.5, 1.0, 1.5]}
      - {compensator: model_based, model_copy: {site2: {scale: {vehicle.mass_kg: 1.1}}}}
    seeds: [1]                           # or {first: 1, count: 64}
    reference: true                      # one ideal-link reference run (default true)
    bags: true                           # false: metrics only (manifest summaries)
    extra:                               # more rows, added to the matrix (not crossed with it)
      - {delay_s: 0.4, compensator: extrapolation}

Sweep axes (lists): ``link.delay_s`` (both directions at once), ``link.<direction>.delay_s``,
``link.jitter``, ``link.loss``, ``compensation[i].lambda``, ``compensation[i].model_copy``,
the draws of ``compensation[i].mismatch`` and ``seeds``
(:mod:`fcev_bringup.experiment_axes`); the runs are their Cartesian product, in file
order, followed by the ``extra`` rows (each crossed with the jitter, loss and seed axes
only). Every other value is a scalar. All runs of one experiment share the cycle, the
step and the sites' parameters, so the engine can batch them (those whose model copies
have the same parameters).

Reference: unless ``reference: false``, the experiment has one run on an ideal link
(constant, no delay, no loss) without compensation, shared by all rows and seeds: the
first such row, else a run ``reference`` added first (``docs/design.md``).

Compensators: ``none`` (zero-order hold of the newest sample), ``sliding`` (the study's
sliding-surface observer, gain ``lambda`` [1/s], or ``adaptive_product`` for
``lambda = product / measured delay``), ``extrapolation`` (linear extrapolation over the
measured delay; ``order``, ``window``), ``model_based`` (a local copy of the remote
site's model driven by the local signals, corrected by the delayed samples; ``filter_s``;
``model_copy`` and ``mismatch`` give the copies parameters of their own) and
``model_aligned`` (the same copies, aligned with an ideal link's exchange:
``docs/compensation.md``).
A sliding gain with ``lambda * t_d >= pi/2`` for the nominal delay ``t_d`` of its receiving
direction is refused unless ``allow_unstable: true``.

Seeds: the link of direction ``site1_to_site2`` is seeded with ``2*seed`` and the one of
``site2_to_site1`` with ``2*seed + 1``, unless the file gives a direction's ``seed``.
"""

from __future__ import annotations

import copy
import itertools
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from fcev_common.contract import COMPENSATOR_KINDS, DIRECTION_NAMES, SITE2_TO_SITE1

from . import experiment_types
from .errors import CHECKS, ExperimentError, ParameterError
from .experiment_axes import SITE_KEYS, CopyVariant, axis, copy_variants, seed_axis, site_source
from .experiment_types import (
    BUILTIN_CYCLES,
    NS_PER_S,
    SITES,  # noqa: F401 -- public through __all__
    CompensatorChoice,
    CycleConfig,
    Experiment,
    RunConfig,
    SiteConfig,  # noqa: F401 -- public through __all__
    default_experiment_path,
    is_ideal_link,
    load_site,
)
from .rigs import parse_rigs

# The observer package (numba kernels) is imported where it is used: importing this module,
# as the fcev command line does for every subcommand, loads no numba kernel.

#: The module's own names, and the experiment types it reads files into (every public name
#: of :mod:`fcev_bringup.experiment_types`).
__all__ = ['REFERENCE_ID', 'TOP_KEYS', 'load_experiment', 'parse_experiment']
__all__ += experiment_types.__all__

#: Keys of an experiment file.
TOP_KEYS = (
    'name',
    'description',
    'cycle',
    'step_s',
    'recording_period_s',
    'diagnostics_period_s',
    'site1',
    'site2',
    'link',
    'compensation',
    'seeds',
    'reference',
    'bags',
    'extra',
    'rigs',
)
#: Id of the reference run added when no row is an ideal, uncompensated one.
REFERENCE_ID = 'reference'
_CYCLE_KEYS = ('name', 'file', 'start_s', 'end_s')
_LINK_KEYS = ('model', 'delay_s', 'jitter', 'trace', 'loss', 'reorder', 'seed')
_OPTION_KEYS = ('order', 'window', 'filter_s', 'delay_filter_s', 'history_s')
_COMPENSATION_KEYS = (
    'compensator',
    'lambda',
    'adaptive_product',
    'allow_unstable',
    'model_copy',
    'mismatch',
    *_OPTION_KEYS,
)
_EXTRA_KEYS = ('delay_s', *DIRECTION_NAMES, *_COMPENSATION_KEYS)
_HALF_PI = math.pi / 2.0

#: One row before the seeds: (link, shared delay, per-direction keys, entry, lambda,
#: model-copy variant, name).
_Row = tuple[
    Mapping[str, Any],
    object,
    dict[str, Mapping[str, Any]],
    Mapping[str, Any],
    object,
    CopyVariant,
    str,
]


def _cycle(section: object, base: Path) -> CycleConfig:
    if isinstance(section, str):
        section = {'name': section}
    d = CHECKS.keys({'name': 'wltc_class3b'} if section is None else section, _CYCLE_KEYS, 'cycle')
    name, file = d.get('name'), d.get('file')
    if (name is None) == (file is None):
        raise ParameterError(
            'cycle',
            dict(d),
            '-',
            f'exactly one of cycle.name ({", ".join(BUILTIN_CYCLES)}) or cycle.file',
        )
    if name is not None:
        CHECKS.choice(name, 'cycle.name', BUILTIN_CYCLES)
    if file is not None:
        path = (base / str(file)).resolve()
        if not path.is_file():
            raise ParameterError(
                'cycle.file',
                str(file),
                '-',
                f'an existing CSV file (time s, speed km/h); not found: {path}',
            )
        file = str(path)
    start = d.get('start_s')
    end = d.get('end_s')
    start = None if start is None else CHECKS.number(start, 'cycle.start_s', 's', 0.0, 1e6)
    end = None if end is None else CHECKS.number(end, 'cycle.end_s', 's', 0.0, 1e6, low_open=True)
    if start is not None and end is not None and end <= start:
        raise ParameterError('cycle.end_s', end, 's', f'a number > cycle.start_s = {start:g}')
    return CycleConfig(name, file, start, end)


def _period(d: Mapping[str, Any], key: str, default: float, step_s: float) -> float:
    value = CHECKS.number(d.get(key, default), key, 's', 0.0, 3600.0, low_open=True)
    ratio = value / step_s
    if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
        raise ParameterError(key, value, 's', f'a positive multiple of step_s = {step_s:g}')
    return value


def _compensator(
    entry: Mapping[str, Any], lam: object, variant: CopyVariant, name: str
) -> CompensatorChoice:
    kind = CHECKS.choice(entry.get('compensator', 'none'), f'{name}.compensator', COMPENSATOR_KINDS)
    allow = CHECKS.flag(entry.get('allow_unstable', False), f'{name}.allow_unstable')
    options = {key: entry[key] for key in _OPTION_KEYS if key in entry}
    product = entry.get('adaptive_product')
    label, copies = variant
    if kind != 'sliding':
        for key, value, unit in (('lambda', lam, '1/s'), ('adaptive_product', product, '-')):
            if value is not None:
                raise ParameterError(
                    f'{name}.{key}',
                    value,
                    unit,
                    f'absent for compensator {kind} (only sliding has a gain)',
                )
        comp = CompensatorChoice(kind, 0.0, None, allow, options, copies, label)
    elif product is not None:
        if lam is not None:
            raise ParameterError(
                f'{name}.lambda', lam, '1/s', 'absent when adaptive_product is given'
            )
        value = CHECKS.number(product, f'{name}.adaptive_product', '-', 0.0, 100.0, low_open=True)
        comp = CompensatorChoice(kind, 0.0, value, allow, options)
    else:
        if lam is None:
            raise ParameterError(
                f'{name}.lambda', None, '1/s', 'a number in (0, 1000] (required for sliding)'
            )
        gain = CHECKS.number(lam, f'{name}.lambda', '1/s', 0.0, 1000.0, low_open=True)
        comp = CompensatorChoice(kind, gain, None, allow, options)
    comp.observer_config(name)  # validates the options (fcev_observer's ParameterError)
    return comp


def _check_stability(
    comp: CompensatorChoice, delays: Mapping[str, float], name: str
) -> CompensatorChoice:
    if comp.adaptive_product is not None:
        if comp.adaptive_product >= _HALF_PI and not comp.allow_unstable:
            raise ParameterError(
                f'{name}.adaptive_product',
                comp.adaptive_product,
                '-',
                f'a number in (0, pi/2 = {_HALF_PI:.4f}) for a stable observer '
                '(or set allow_unstable: true)',
            )
        td = delays[SITE2_TO_SITE1]
        return CompensatorChoice(
            comp.kind,
            comp.adaptive_product / td if td > 0 else 0.0,
            comp.adaptive_product,
            comp.allow_unstable,
            comp.options,
        )
    if comp.kind != 'sliding' or comp.allow_unstable:
        return comp
    for direction in DIRECTION_NAMES:
        td = delays[direction]
        if comp.lambda_per_s * td >= _HALF_PI:
            limit = _HALF_PI / td
            raise ParameterError(
                f'{name}.lambda',
                comp.lambda_per_s,
                '1/s',
                f'a number in (0, {limit:.4g}) for the {td:g} s delay of {direction} '
                f'(lambda*t_d < pi/2 for a stable observer; or set allow_unstable: true)',
            )
    return comp


def _link_configs(
    link: Mapping[str, Any],
    shared_delay: object,
    per_dir: Mapping[str, Mapping[str, Any]],
    seed: int,
    base: Path,
) -> dict[str, Any]:
    from fcev_observer.link import LinkConfig  # noqa: PLC0415 -- cold start: numba kernels

    shared = {
        k: copy.deepcopy(v) for k, v in link.items() if k not in DIRECTION_NAMES and k != 'delay_s'
    }
    out: dict[str, Any] = {}
    for index, direction in enumerate(DIRECTION_NAMES):
        cfg = dict(shared)
        if shared_delay is not None:
            cfg['delay_s'] = shared_delay
        cfg.update(per_dir.get(direction, {}))
        cfg.setdefault('seed', 2 * seed + index)
        out[direction] = LinkConfig.from_dict(cfg, name=f'link.{direction}', base_dir=base)
    return out


def _delay_id(delays: Mapping[str, float]) -> str:
    ms = [round(delays[d] * 1000.0) for d in DIRECTION_NAMES]
    return f'd{ms[0]}' if ms[0] == ms[1] else f'd{ms[0]}-{ms[1]}'


def _link_variants(link: Mapping[str, Any]) -> list[tuple[str, Mapping[str, Any]]]:
    """The shared link keys with one value of each of the jitter and loss axes."""
    jitters = axis(link['jitter'], 'link.jitter') if 'jitter' in link else [None]
    losses = axis(link['loss'], 'link.loss') if 'loss' in link else [None]
    out = []
    for (i, jitter), (j, loss) in itertools.product(enumerate(jitters), enumerate(losses)):
        variant = dict(link)
        label = ''
        for key, value, index, n, short in (
            ('jitter', jitter, i, len(jitters), 'j'),
            ('loss', loss, j, len(losses), 'x'),
        ):
            if value is not None:
                variant[key] = value
            if n > 1:
                label += f'_{short}{index}'
        out.append((label, variant))
    return out


def _with_reference(runs: list[RunConfig], seed: int, base: Path) -> list[RunConfig]:
    """Mark the first ideal, uncompensated run as the reference, or add one first."""
    for i, run in enumerate(runs):
        ideal = all(is_ideal_link(run.links[d]) for d in DIRECTION_NAMES)
        if ideal and run.compensator.kind == 'none' and not run.compensator.model_copy:
            return [*runs[:i], run.as_reference(), *runs[i + 1 :]]
    if any(run.id == REFERENCE_ID for run in runs):
        raise ParameterError(
            'reference', True, '-', f'false, or no other run named {REFERENCE_ID!r}'
        )
    links = _link_configs({'model': 'constant'}, 0.0, {}, seed, base)
    return [RunConfig(REFERENCE_ID, seed, links, CompensatorChoice(), reference=True), *runs]


def parse_experiment(
    data: Mapping[str, Any],
    base_dir: str | os.PathLike[str] | None = None,
    source: str | None = None,
) -> Experiment:
    """Validate an experiment mapping and expand its sweeps.

    Parameters
    ----------
    data : mapping
        Parsed YAML document (see the module documentation).
    base_dir : path-like, optional
        Directory relative file names are taken from (the experiment file's).
    source : str, optional
        Name of the file, for the manifest.

    Returns
    -------
    Experiment
        The validated experiment with its runs.

    Raises
    ------
    ParameterError
        A key is unknown or a value out of range (the message names the key, the
        value, the allowed values and the unit). Link and site parameters raise the
        ``ParameterError`` of ``fcev_observer`` / ``fcev_site1`` / ``fcev_site2``.
    """
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    d = CHECKS.keys(data, TOP_KEYS, '')
    name = str(d.get('name', Path(source).stem if source else 'experiment'))
    cycle = _cycle(d.get('cycle'), base)
    step_s = CHECKS.number(d.get('step_s', 0.01), 'step_s', 's', 0.0, 1.0, low_open=True)
    if abs(step_s * NS_PER_S - round(step_s * NS_PER_S)) > 1e-3:
        raise ParameterError('step_s', step_s, 's', 'a whole number of nanoseconds in (0, 1]')
    recording = _period(d, 'recording_period_s', 0.1, step_s)
    diagnostics = _period(d, 'diagnostics_period_s', 1.0, step_s)
    site1 = site_source(d.get('site1'), 'site1', base, SITE_KEYS)
    site2 = site_source(d.get('site2'), 'site2', base, SITE_KEYS)
    reference = CHECKS.flag(d.get('reference', True), 'reference')
    bags = CHECKS.flag(d.get('bags', True), 'bags')

    link = CHECKS.keys(d.get('link'), (*_LINK_KEYS, *DIRECTION_NAMES), 'link')
    per_dir_raw = {
        direction: CHECKS.keys(link.get(direction), _LINK_KEYS, f'link.{direction}')
        for direction in DIRECTION_NAMES
    }
    shared_delays = axis(link.get('delay_s', 0.0), 'link.delay_s')
    for value in shared_delays:
        CHECKS.number(value, 'link.delay_s', 's', 0.0, 3600.0)
    dir_axes = {
        direction: axis(per_dir_raw[direction]['delay_s'], f'link.{direction}.delay_s')
        if 'delay_s' in per_dir_raw[direction]
        else [None]
        for direction in DIRECTION_NAMES
    }
    link_variants = _link_variants(link)
    seeds = seed_axis(d.get('seeds', [1]))

    compensation = d.get('compensation', [{'compensator': 'none'}])
    if isinstance(compensation, Mapping):
        compensation = [compensation]
    if not isinstance(compensation, list) or not compensation:
        raise ParameterError(
            'compensation', compensation, '-', 'a non-empty list of {compensator, lambda, ...}'
        )
    variants: list[tuple[Mapping[str, Any], object, CopyVariant, str]] = []
    for i, entry in enumerate(compensation):
        entry_name = f'compensation[{i}]'
        entry = CHECKS.keys(entry, _COMPENSATION_KEYS, entry_name)
        kind = CHECKS.choice(
            entry.get('compensator', 'none'), f'{entry_name}.compensator', COMPENSATOR_KINDS
        )
        for lam in axis(entry.get('lambda'), f'{entry_name}.lambda'):
            for variant in copy_variants(entry, kind, entry_name, base):
                variants.append((entry, lam, variant, entry_name))

    rows: list[tuple[str, _Row]] = []
    for link_label, link_d in link_variants:
        for shared in shared_delays:
            for dir_delays in itertools.product(*(dir_axes[d] for d in DIRECTION_NAMES)):
                per_dir: dict[str, Mapping[str, Any]] = {}
                for direction, value in zip(DIRECTION_NAMES, dir_delays):
                    entry = {k: v for k, v in per_dir_raw[direction].items() if k != 'delay_s'}
                    if value is not None:
                        entry['delay_s'] = value
                    per_dir[direction] = entry
                for entry, lam, variant, entry_name in variants:
                    row = (link_d, shared, per_dir, entry, lam, variant, entry_name)
                    rows.append((link_label, row))
    extra = d.get('extra') or []
    if not isinstance(extra, list):
        raise ParameterError('extra', extra, '-', 'a list of {delay_s, compensator, lambda, ...}')
    for i, raw in enumerate(extra):
        entry_name = f'extra[{i}]'
        entry = CHECKS.keys(raw, _EXTRA_KEYS, entry_name)
        per_dir = {
            d: CHECKS.keys(entry.get(d), _LINK_KEYS, f'{entry_name}.{d}') for d in DIRECTION_NAMES
        }
        shared = entry.get('delay_s', link.get('delay_s', 0.0))
        if isinstance(shared, list):
            raise ParameterError(
                f'{entry_name}.delay_s',
                shared,
                's',
                'a number in [0, 3600] (extra rows are not sweeps)',
            )
        CHECKS.number(shared, f'{entry_name}.delay_s', 's', 0.0, 3600.0)
        lam = entry.get('lambda')
        if isinstance(lam, list):
            raise ParameterError(
                f'{entry_name}.lambda', lam, '1/s', 'a number (extra rows are not sweeps)'
            )
        kind = CHECKS.choice(
            entry.get('compensator', 'none'), f'{entry_name}.compensator', COMPENSATOR_KINDS
        )
        for variant in copy_variants(entry, kind, entry_name, base):
            for link_label, link_d in link_variants:
                rows.append(
                    (link_label, (link_d, shared, per_dir, entry, lam, variant, entry_name))
                )

    runs: list[RunConfig] = []
    seen: set[str] = set()
    for seed, (link_label, row) in itertools.product(seeds, rows):
        link_d, shared, per_dir, entry, lam, variant, entry_name = row
        links = _link_configs(link_d, shared, per_dir, seed, base)
        delays = {d: float(links[d].nominal_delay_s()) for d in DIRECTION_NAMES}
        comp = _check_stability(_compensator(entry, lam, variant, entry_name), delays, entry_name)
        for direction in DIRECTION_NAMES:  # e.g. history_s must exceed the delay (observer's check)
            comp.observer_config(f'{entry_name}.{direction}').validate_for_delay(delays[direction])
        run_id = f'{_delay_id(delays)}{link_label}_{comp.label}' + (
            f'_s{seed}' if len(seeds) > 1 else ''
        )
        if run_id in seen:
            raise ParameterError(
                entry_name,
                dict(entry),
                '-',
                f'a row different from the others (run {run_id} appears twice)',
            )
        seen.add(run_id)
        runs.append(RunConfig(run_id, seed, links, comp))
    if reference:
        runs = _with_reference(runs, seeds[0], base)
    experiment = Experiment(
        name,
        source,
        cycle,
        step_s,
        recording,
        diagnostics,
        site1,
        site2,
        tuple(runs),
        bags,
        parse_rigs(d.get('rigs'), step_s),
    )
    for which, site in (('site1', site1), ('site2', site2)):
        load_site(which, site, cycle)  # raises the site package's ParameterError naming the key
    for run in runs:
        for which in run.compensator.model_copy:
            experiment.copy_params(run, which)  # the copies' keys, named likewise
    return experiment


def load_experiment(path: str | os.PathLike[str] | None = None) -> Experiment:
    """Read, validate and expand an experiment file.

    Parameters
    ----------
    path : path-like, optional
        YAML file; the default experiment (:func:`default_experiment_path`) when omitted.

    Returns
    -------
    Experiment
        The validated experiment.

    Raises
    ------
    ExperimentError
        The file is missing or not YAML.
    ParameterError
        A key is unknown or a value is out of range.
    """
    file = Path(path) if path is not None else default_experiment_path()
    try:
        text = file.read_text(encoding='utf-8')
    except OSError as exc:
        msg = f'{file}: cannot read experiment file ({exc.strerror})'
        raise ExperimentError(msg) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        problem = getattr(exc, 'problem', None) or 'syntax error'
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        msg = f'{file}: not valid YAML ({problem}{where})'
        raise ExperimentError(msg) from None
    if not isinstance(data, Mapping):
        msg = (
            f'{file}: an experiment file must be a YAML mapping with the keys {", ".join(TOP_KEYS)}'
        )
        raise ExperimentError(msg)
    return parse_experiment(data, base_dir=file.resolve().parent, source=str(file))
