# SPDX-License-Identifier: Apache-2.0
"""The validated pieces of an experiment: cycle, site sources, compensator choice, runs.

:mod:`fcev_bringup.experiment` reads and expands experiment files into these types; the
engines (:mod:`fcev_bringup.engine`, :mod:`fcev_bringup.graph`) read them. The contract of
the experiment-file keys is in ``docs/design.md`` ("Experiment files").
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from fcev_common.contract import DIRECTION_NAMES

from .errors import ExperimentError, ParameterError

# The site and observer packages (numba kernels) are imported where they are used: importing
# this module, as the fcev command line does for every subcommand, loads no numba kernel.

__all__ = [
    'BUILTIN_CYCLES',
    'NS_PER_S',
    'SITES',
    'CompensatorChoice',
    'CycleConfig',
    'Experiment',
    'RunConfig',
    'SiteConfig',
    'default_experiment_path',
    'is_ideal_link',
    'load_site',
]

#: Built-in drive cycles.
BUILTIN_CYCLES = ('wltc_class3b',)
#: The sites, also the keys of a compensator's ``model_copy``.
SITES = ('site1', 'site2')
#: Nanoseconds per second.
NS_PER_S = 1_000_000_000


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


def is_ideal_link(link: Any) -> bool:
    """True for an ideal link: model ``constant``, no delay, no loss (hence no jitter)."""
    return link.model == 'constant' and link.delay_s == 0.0 and link.loss.model == 'none'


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
        ``{dotted name: value}`` applied after the preset and the file.
    scale : mapping
        ``{dotted name: factor}`` multiplying the values then (model copies only).
    """

    preset: str | None = None
    file: str | None = None
    overrides: Mapping[str, Any] = field(default_factory=dict)
    scale: Mapping[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain mapping (for the manifest; ``scale`` only when there is one)."""
        out = {'preset': self.preset, 'file': self.file, 'overrides': dict(self.overrides)}
        if self.scale:
            out['scale'] = dict(self.scale)
        return out

    def under(self, copy: SiteConfig) -> SiteConfig:
        """This site's source with a model copy's on top (``docs/design.md``).

        ``copy``'s preset and file replace this one's, its overrides follow this one's and
        its scale multiplies this one's.
        """
        scale = dict(self.scale)
        for name, factor in copy.scale.items():
            scale[name] = scale.get(name, 1.0) * factor
        return SiteConfig(
            copy.preset if copy.preset is not None else self.preset,
            copy.file if copy.file is not None else self.file,
            {**self.overrides, **copy.overrides},
            scale,
        )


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
    model_copy : mapping of str to SiteConfig
        ``model_based``: the source of the copy of ``site1`` / ``site2`` on top of the
        site's own (:meth:`SiteConfig.under`); empty: exact copies.
    copy_label : str
        Run-id part of the model copies (``mc<hash>``, ``m<draw>``), empty for exact ones.
    """

    kind: str = 'none'
    lambda_per_s: float = 0.0
    adaptive_product: float | None = None
    allow_unstable: bool = False
    options: Mapping[str, Any] = field(default_factory=dict)
    model_copy: Mapping[str, SiteConfig] = field(default_factory=dict)
    copy_label: str = ''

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
        return f'{text}_{self.copy_label}' if self.copy_label else text

    @property
    def copy_key(self) -> str:
        """Key of the model copies' parameter sources (equal keys: equal copies)."""
        return json.dumps({k: v.to_dict() for k, v in sorted(self.model_copy.items())})

    @staticmethod
    def copy_hash(model_copy: Mapping[str, SiteConfig]) -> str:
        """Short hash of a ``model_copy`` (the ``mc<hash>`` run-id part)."""
        text = json.dumps({k: v.to_dict() for k, v in sorted(model_copy.items())})
        return hashlib.sha1(text.encode()).hexdigest()[:6]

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
        copies = out.pop('model_copy')
        label = out.pop('copy_label')
        if copies:
            out['model_copy'] = {k: v.to_dict() for k, v in sorted(copies.items())}
            out['copy_label'] = label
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
    reference : bool
        The experiment's reference run (ideal link, no compensation).
    """

    id: str
    seed: int
    links: Mapping[str, Any]
    compensator: CompensatorChoice
    reference: bool = False

    def as_reference(self) -> RunConfig:
        """The same run marked as the reference."""
        return replace(self, reference=True)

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
    bags : bool
        Write a bag per run (``False``: metrics only).
    rigs : tuple of fcev_bringup.rigs.RigConfig
        The components that are rigs, with their parameters (empty: all models).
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
    bags: bool = True
    rigs: tuple = ()

    @property
    def dt_ns(self) -> int:
        """Step [ns]."""
        return round(self.step_s * NS_PER_S)

    @property
    def reference(self) -> RunConfig | None:
        """The reference run (ideal link, no compensation), ``None`` if the file has none."""
        return next((run for run in self.runs if run.reference), None)

    def copy_site(self, run: RunConfig, which: str) -> SiteConfig:
        """Parameter source of the model copy of site ``which`` in ``run``."""
        site = getattr(self, which)
        copy = run.compensator.model_copy.get(which)
        return site if copy is None else site.under(copy)

    def copy_params(self, run: RunConfig, which: str) -> Any:
        """Validated parameters of the model copy of site ``which`` in ``run``."""
        return load_site(which, self.copy_site(run, which), self.cycle)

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

        copies = {}
        if run.compensator.model_copy:
            copies = {'model_copies': {w: site_values(w, self.copy_site(run, w)) for w in SITES}}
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
            **copies,
            'seed': run.seed,
            'reference': run.reference,
        }


def load_site(which: str, site: SiteConfig, cycle: CycleConfig | None = None) -> Any:
    """Validated parameters of a site (site 1's ``drive_cycle`` follows the experiment's cycle).

    ``site.scale`` multiplies the values of preset, file and overrides.

    Raises
    ------
    ParameterError
        A ``scale`` name is no numeric parameter of the site (the site packages raise
        their own ``ParameterError`` for the other keys).
    """
    params = _load_unscaled(which, site, cycle)
    if not site.scale:
        return params
    flat = params.to_flat()
    scaled = dict(site.overrides)
    for name, factor in site.scale.items():
        value = flat.get(name)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(
                f'{which}.scale.{name}',
                factor,
                '-',
                'a factor of a numeric parameter of the site (dotted name, e.g. '
                f'{next(k for k, v in flat.items() if isinstance(v, float))})',
            )
        scaled[name] = float(value) * float(factor)
    return _load_unscaled(which, replace(site, overrides=scaled), cycle)


def _load_unscaled(which: str, site: SiteConfig, cycle: CycleConfig | None) -> Any:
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
