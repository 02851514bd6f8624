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
    seeds: [1]
    extra:                               # more rows, added to the matrix (not crossed with it)
      - {delay_s: 0.4, compensator: extrapolation}

Sweep axes (lists): ``link.delay_s`` (both directions at once), ``link.<direction>.delay_s``,
``compensation[i].lambda`` and ``seeds``; the runs are their Cartesian product, in file
order, followed by the ``extra`` rows (each crossed with ``seeds`` only). Every other value
is a scalar. All runs of one experiment share the cycle, the step and the model parameters,
so the engine can batch them.

Compensators: ``none`` (zero-order hold of the newest sample), ``sliding`` (the study's
sliding-surface observer, gain ``lambda`` [1/s], or ``adaptive_product`` for
``lambda = product / measured delay``), ``extrapolation`` (linear extrapolation over the
measured delay; ``order``, ``window``) and ``model_based`` (a local copy of the remote
site's model driven by the local signals, corrected by the delayed samples; ``filter_s``).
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
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import yaml

from fcev_common.contract import COMPENSATOR_KINDS, DIRECTION_NAMES, SITE2_TO_SITE1

from .errors import CHECKS, ExperimentError, ParameterError

# The site and observer packages (numba kernels) are imported where they are used: importing
# this module, as the fcev command line does for every subcommand, loads no numba kernel.

__all__ = [
    'CompensatorChoice',
    'CycleConfig',
    'Experiment',
    'RunConfig',
    'SiteConfig',
    'default_experiment_path',
    'load_experiment',
    'load_site',
    'parse_experiment',
]

#: Built-in drive cycles.
BUILTIN_CYCLES = ('wltc_class3b',)

_TOP_KEYS = (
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
    'extra',
)
_CYCLE_KEYS = ('name', 'file', 'start_s', 'end_s')
_SITE_KEYS = ('preset', 'file', 'overrides')
_LINK_KEYS = ('model', 'delay_s', 'jitter', 'trace', 'loss', 'reorder', 'seed')
_OPTION_KEYS = ('order', 'window', 'filter_s', 'delay_filter_s', 'history_s')
_COMPENSATION_KEYS = ('compensator', 'lambda', 'adaptive_product', 'allow_unstable', *_OPTION_KEYS)
_EXTRA_KEYS = ('delay_s', *DIRECTION_NAMES, *_COMPENSATION_KEYS)
_HALF_PI = math.pi / 2.0
_NS_PER_S = 1_000_000_000


def default_experiment_path() -> Path:
    """Path of the default experiment ``config/experiments/paper.yaml``.

    Returns
    -------
    pathlib.Path
        The source tree's file if present, else the installed share directory's.
    """
    here = Path(__file__).resolve().parents[1] / 'config' / 'experiments' / 'paper.yaml'
    if here.is_file():
        return here
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        candidate = (
            Path(prefix) / 'share' / 'fcev_bringup' / 'config' / 'experiments' / 'paper.yaml'
        )
        if prefix and candidate.is_file():
            return candidate
    return here


def _axis(value: object, name: str) -> list[Any]:
    if isinstance(value, list):
        if not value:
            raise ParameterError(name, value, '-', 'a value or a non-empty list of values')
        return list(value)
    return [value]


@dataclass(frozen=True)
class CycleConfig:
    """Drive cycle of an experiment.

    Attributes
    ----------
    name : str or None
        Built-in cycle (``wltc_class3b``), or ``None`` when ``file`` is given.
    file : str or None
        CSV file (time [s], speed [km/h]), absolute path.
    start_s, end_s : float or None
        Segment of the cycle to run [s] (``None``: from the start / to the end).
    """

    name: str | None = 'wltc_class3b'
    file: str | None = None
    start_s: float | None = None
    end_s: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain mapping (for the manifest)."""
        return {'name': self.name, 'file': self.file, 'start_s': self.start_s, 'end_s': self.end_s}


@dataclass(frozen=True)
class SiteConfig:
    """Parameter source of one site: ROS parameter file, preset and overrides.

    Attributes
    ----------
    preset : str or None
        Preset name (``None``: the file's, else ``default``).
    file : str or None
        ROS 2 parameter file (``None``: the package's default file).
    overrides : mapping
        ``{dotted name: value}`` applied last.
    """

    preset: str | None = None
    file: str | None = None
    overrides: Mapping[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain mapping (for the manifest)."""
        return {'preset': self.preset, 'file': self.file, 'overrides': dict(self.overrides)}


@dataclass(frozen=True)
class CompensatorChoice:
    """The compensator a run uses at both receiving sides (one instance per received signal).

    An experiment row's choice; :meth:`observer_config` turns it into the observer's
    kernel configuration (:class:`fcev_observer.compensators.CompensatorConfig`) for
    one signal.

    Attributes
    ----------
    kind : str
        One of :data:`fcev_common.contract.COMPENSATOR_KINDS`.
    lambda_per_s : float
        Gain of the ``sliding`` observer [1/s]; 0 for the other kinds. In the adaptive
        mode: the gain at the nominal delay of direction ``site2_to_site1``
        (informational; the observer adapts it to the measured delay).
    adaptive_product : float or None
        ``lambda * t_d`` kept by the delay-adaptive mode [-], else ``None``.
    allow_unstable : bool
        Accept ``lambda * t_d >= pi/2``.
    options : mapping
        Further keys of ``fcev_observer.compensators.CompensatorConfig``: ``order`` and
        ``window`` (extrapolation), ``filter_s`` (model-based residual low-pass [s]),
        ``delay_filter_s`` [s], ``history_s`` [s].
    """

    kind: str = 'none'
    lambda_per_s: float = 0.0
    adaptive_product: float | None = None
    allow_unstable: bool = False
    options: Mapping[str, Any] = field(default_factory=dict)

    @property
    def label(self) -> str:
        """Run-id part, e.g. ``sliding_l0.5``, ``none``, ``sliding_adaptive_p0.368``."""
        if self.adaptive_product is not None:
            text = f'{self.kind}_adaptive_p{self.adaptive_product:g}'
        elif self.kind == 'sliding':
            text = f'{self.kind}_l{self.lambda_per_s:g}'
        else:
            text = self.kind
        for key, short in (
            ('order', 'o'),
            ('window', 'w'),
            ('filter_s', 'f'),
            ('delay_filter_s', 'df'),
        ):
            if key in self.options:
                text += f'_{short}{self.options[key]:g}'
        return text

    def observer_config(self, signal: str) -> Any:
        """``fcev_observer`` configuration of the compensator of one received signal.

        Parameters
        ----------
        signal : str
            Name used in error messages (e.g. ``site2.torque_demand``).
        """
        from fcev_observer.compensators import (  # noqa: PLC0415 -- cold start: numba kernels
            CompensatorConfig as ObserverConfig,
        )

        d: dict[str, Any] = {
            'type': self.kind,
            'allow_unstable': self.allow_unstable,
            **self.options,
        }
        if self.kind == 'sliding':
            if self.adaptive_product is not None:
                d.update(adaptive=True, lambda_delay_product=self.adaptive_product)
            else:
                d['lambda'] = self.lambda_per_s
        return ObserverConfig.from_dict(d, name=signal)

    def to_dict(self) -> dict[str, Any]:
        """Plain mapping with the keys of an experiment file's row (for the manifest)."""
        keys = {'kind': 'compensator', 'lambda_per_s': 'lambda'}
        out = {keys.get(f.name, f.name): getattr(self, f.name) for f in fields(self)}
        out.update(out.pop('options'))
        return out


@dataclass(frozen=True)
class RunConfig:
    """One run of an experiment.

    Attributes
    ----------
    id : str
        Run identifier, e.g. ``d400_sliding_l0.5`` (unique within the experiment).
    seed : int
        Seed of the run [-].
    links : mapping of str to fcev_observer.link.LinkConfig
        Link of each direction of :data:`fcev_common.contract.DIRECTION_NAMES`.
    compensator : CompensatorChoice
        Compensator at both receiving sides.
    """

    id: str
    seed: int
    links: Mapping[str, Any]
    compensator: CompensatorChoice

    @property
    def delay_s(self) -> dict[str, float]:
        """Nominal one-way delay per direction [s]."""
        return {d: float(self.links[d].nominal_delay_s()) for d in DIRECTION_NAMES}


@dataclass(frozen=True)
class Experiment:
    """A validated experiment: shared settings and the expanded runs.

    Attributes
    ----------
    name : str
        Experiment name.
    source : str or None
        File the experiment was read from.
    cycle : CycleConfig
        Drive cycle.
    step_s : float
        Engine step ``dt`` [s].
    recording_period_s : float
        Recording period of the state topics [s], a multiple of ``step_s``.
    diagnostics_period_s : float
        Period of ``/diagnostics`` and ``/link/statistics`` [s], a multiple of ``step_s``.
    site1, site2 : SiteConfig
        Parameter sources of the sites.
    runs : tuple of RunConfig
        The runs, in order.
    """

    name: str
    source: str | None
    cycle: CycleConfig
    step_s: float
    recording_period_s: float
    diagnostics_period_s: float
    site1: SiteConfig
    site2: SiteConfig
    runs: tuple[RunConfig, ...]

    @property
    def dt_ns(self) -> int:
        """Step [ns]."""
        return round(self.step_s * _NS_PER_S)

    def run(self, run_id: str) -> RunConfig:
        """The run named ``run_id``."""
        for run in self.runs:
            if run.id == run_id:
                return run
        msg = (
            f'run {run_id!r} not in experiment {self.name!r}; '
            f'runs: {", ".join(r.id for r in self.runs)}'
        )
        raise ExperimentError(msg)

    def resolved(self, run: RunConfig) -> dict[str, Any]:
        """Full resolved configuration of a run (the manifest's ``config``).

        Returns
        -------
        dict
            Cycle, step, periods, site parameter sources and resolved values, both links
            (every field of their configuration) and the compensator.
        """

        def site_values(loader_name: str, site: SiteConfig) -> dict[str, Any]:
            params = load_site(loader_name, site, self.cycle)
            values = params.to_flat() if hasattr(params, 'to_flat') else params.as_dict()
            return {**site.to_dict(), 'values': values}

        return {
            'experiment': self.name,
            'source': self.source,
            'run_id': run.id,
            'cycle': self.cycle.to_dict(),
            'step_s': self.step_s,
            'recording_period_s': self.recording_period_s,
            'diagnostics_period_s': self.diagnostics_period_s,
            'site1': site_values('site1', self.site1),
            'site2': site_values('site2', self.site2),
            'link': {d: asdict(run.links[d]) for d in DIRECTION_NAMES},
            'compensator': run.compensator.to_dict(),
            'seed': run.seed,
        }


def load_site(which: str, site: SiteConfig, cycle: CycleConfig | None = None) -> Any:
    """Validated parameters of a site (site 1's ``drive_cycle`` follows the experiment's cycle)."""
    overrides = dict(site.overrides)
    if which == 'site1':
        from fcev_site1.site import load_site1_params  # noqa: PLC0415 -- cold start: numba kernels

        if cycle is not None:
            overrides['drive_cycle'] = cycle.file if cycle.file is not None else str(cycle.name)
        return load_site1_params(
            site.file, preset=site.preset or 'default', overrides=overrides or None
        )
    from fcev_site2.params import load_site2_params  # noqa: PLC0415 -- cold start: numba kernels

    return load_site2_params(
        site.file, preset=site.preset or 'default', overrides=overrides or None
    )


def _site(section: object, name: str, base: Path) -> SiteConfig:
    d = CHECKS.keys(section, _SITE_KEYS, name)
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
    return SiteConfig(preset, file, dict(overrides))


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


def _compensator(entry: Mapping[str, Any], lam: object, name: str) -> CompensatorChoice:
    kind = CHECKS.choice(entry.get('compensator', 'none'), f'{name}.compensator', COMPENSATOR_KINDS)
    allow = CHECKS.flag(entry.get('allow_unstable', False), f'{name}.allow_unstable')
    options = {key: entry[key] for key in _OPTION_KEYS if key in entry}
    product = entry.get('adaptive_product')
    if kind != 'sliding':
        for key, value, unit in (('lambda', lam, '1/s'), ('adaptive_product', product, '-')):
            if value is not None:
                raise ParameterError(
                    f'{name}.{key}',
                    value,
                    unit,
                    f'absent for compensator {kind} (only sliding has a gain)',
                )
        comp = CompensatorChoice(kind, 0.0, None, allow, options)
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
    comp.observer_config(
        name
    )  # validates the options (fcev_observer's ParameterError names the key)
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
    d = CHECKS.keys(data, _TOP_KEYS, '')
    name = str(d.get('name', Path(source).stem if source else 'experiment'))
    cycle = _cycle(d.get('cycle'), base)
    step_s = CHECKS.number(d.get('step_s', 0.01), 'step_s', 's', 0.0, 1.0, low_open=True)
    if abs(step_s * _NS_PER_S - round(step_s * _NS_PER_S)) > 1e-3:
        raise ParameterError('step_s', step_s, 's', 'a whole number of nanoseconds in (0, 1]')
    recording = _period(d, 'recording_period_s', 0.1, step_s)
    diagnostics = _period(d, 'diagnostics_period_s', 1.0, step_s)
    site1 = _site(d.get('site1'), 'site1', base)
    site2 = _site(d.get('site2'), 'site2', base)

    link = CHECKS.keys(d.get('link'), (*_LINK_KEYS, *DIRECTION_NAMES), 'link')
    per_dir_raw = {
        direction: CHECKS.keys(link.get(direction), _LINK_KEYS, f'link.{direction}')
        for direction in DIRECTION_NAMES
    }
    shared_delays = _axis(link.get('delay_s', 0.0), 'link.delay_s')
    for value in shared_delays:
        CHECKS.number(value, 'link.delay_s', 's', 0.0, 3600.0)
    dir_axes = {
        direction: _axis(per_dir_raw[direction]['delay_s'], f'link.{direction}.delay_s')
        if 'delay_s' in per_dir_raw[direction]
        else [None]
        for direction in DIRECTION_NAMES
    }
    seeds_raw = _axis(d.get('seeds', [1]), 'seeds')
    seeds: list[int] = []
    for seed in seeds_raw:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ParameterError('seeds', seed, '-', 'an integer >= 0 or a list of them')
        seeds.append(seed)

    compensation = d.get('compensation', [{'compensator': 'none'}])
    if isinstance(compensation, Mapping):
        compensation = [compensation]
    if not isinstance(compensation, list) or not compensation:
        raise ParameterError(
            'compensation', compensation, '-', 'a non-empty list of {compensator, lambda, ...}'
        )
    variants: list[tuple[Mapping[str, Any], object, str]] = []
    for i, entry in enumerate(compensation):
        entry_name = f'compensation[{i}]'
        entry = CHECKS.keys(entry, _COMPENSATION_KEYS, entry_name)
        for lam in _axis(entry.get('lambda'), f'{entry_name}.lambda'):
            variants.append((entry, lam, entry_name))

    rows: list[
        tuple[
            Mapping[str, Any], object, dict[str, Mapping[str, Any]], Mapping[str, Any], object, str
        ]
    ] = []
    for shared in shared_delays:
        for dir_delays in itertools.product(*(dir_axes[d] for d in DIRECTION_NAMES)):
            per_dir: dict[str, Mapping[str, Any]] = {}
            for direction, value in zip(DIRECTION_NAMES, dir_delays):
                entry = {k: v for k, v in per_dir_raw[direction].items() if k != 'delay_s'}
                if value is not None:
                    entry['delay_s'] = value
                per_dir[direction] = entry
            for entry, lam, entry_name in variants:
                rows.append((link, shared, per_dir, entry, lam, entry_name))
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
        rows.append((link, shared, per_dir, entry, lam, entry_name))

    runs: list[RunConfig] = []
    seen: set[str] = set()
    for seed, (link_d, shared, per_dir, entry, lam, entry_name) in itertools.product(seeds, rows):
        links = _link_configs(link_d, shared, per_dir, seed, base)
        delays = {d: float(links[d].nominal_delay_s()) for d in DIRECTION_NAMES}
        comp = _check_stability(_compensator(entry, lam, entry_name), delays, entry_name)
        for direction in DIRECTION_NAMES:  # e.g. history_s must exceed the delay (observer's check)
            comp.observer_config(f'{entry_name}.{direction}').validate_for_delay(delays[direction])
        run_id = f'{_delay_id(delays)}_{comp.label}' + (f'_s{seed}' if len(seeds) > 1 else '')
        if run_id in seen:
            raise ParameterError(
                entry_name,
                dict(entry),
                '-',
                f'a row different from the others (run {run_id} appears twice)',
            )
        seen.add(run_id)
        runs.append(RunConfig(run_id, seed, links, comp))
    experiment = Experiment(
        name, source, cycle, step_s, recording, diagnostics, site1, site2, tuple(runs)
    )
    for which, site in (('site1', site1), ('site2', site2)):
        load_site(which, site, cycle)  # raises the site package's ParameterError naming the key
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
            f'{file}: an experiment file must be a YAML mapping with the keys '
            f'{", ".join(_TOP_KEYS)}'
        )
        raise ExperimentError(msg)
    return parse_experiment(data, base_dir=file.resolve().parent, source=str(file))
