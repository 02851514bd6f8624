# SPDX-License-Identifier: Apache-2.0
"""Run descriptions, the study matrix and the common time grid.

A results directory is described either by the manifest written by the engines
(``manifest.json``, layout in ``docs/design.md``) or, for bags recorded elsewhere, by a
run description file the user writes (``runs.yaml``, ``runs.yml`` or ``runs.json`` in the
directory, or any file given explicitly)::

    runs:
      - id: d0            # run identifier
        bag: bags/d0      # bag directory, relative to the description file
        delay_s: 0.0      # one-way delay [s]: a number (both directions) or
                          # {site1_to_site2: 0.25, site2_to_site1: 0.25}
        compensator: none # none, sliding, extrapolation, model_based, ...
        lambda: null      # observer gain [1/s] (null without a gain)

A manifest entry with ``"bag": null`` (an experiment with ``bags: false``) has no bag: its
run is described by the manifest's metrics alone (:mod:`fcev_analysis.metrics`).

Time base: the ``header.stamp`` of the state topics (the sample time), relative to the
run's first vehicle state sample, so that runs recorded at different wall-clock times
line up. Signals are linearly interpolated onto a common grid that spans the overlap of
all runs, with the recording period as default spacing.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from fcev_common.contract import SITE1_TO_SITE2, SITE2_TO_SITE1

from .bags import TopicData, read_topics
from .errors import BagError, ParameterError, RunSetError

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

__all__ = [
    'REQUEST',
    'SIGNALS',
    'Run',
    'RunSet',
    'RunSpec',
    'description_file',
    'load_run_specs',
    'load_runs',
    'reference_spec',
    'same_link',
]

#: Compared signals: name -> (topic, field, unit).
SIGNALS: dict[str, tuple[str, str, str]] = {
    'vehicle_speed': ('/site2/vehicle/state', 'speed', 'm/s'),
    'fuel_cell_power': ('/site1/fuel_cell/state', 'power', 'W'),
    'battery_power': ('/site1/battery/power', 'power', 'W'),
    'motor_torque': ('/site2/motor/state', 'torque', 'N*m'),
}

#: Topics and fields the analysis reads from every bag.
REQUEST: dict[str, tuple[str, ...]] = {
    '/site2/vehicle/state': ('speed', 'distance'),
    '/site1/fuel_cell/state': ('power', 'h2_consumed'),
    '/site1/battery/power': ('power',),
    '/site1/battery/state': ('percentage',),
    '/site2/motor/state': ('torque',),
    '/site1/driver/state': ('reference_speed',),
}

_TIME_TOPIC = '/site2/vehicle/state'


@dataclass(frozen=True)
class RunSpec:
    """Configuration of one run.

    Attributes
    ----------
    run_id : str
        Run identifier.
    bag : pathlib.Path or None
        Bag directory; None for a run recorded without a bag (manifest ``"bag": null``).
    delay_s : tuple[float, float]
        One-way delays (site1_to_site2, site2_to_site1) [s].
    compensator : str
        Compensator name (``none`` for the uncompensated run).
    lam : float or None
        Observer gain [1/s], None without a gain.
    engine : str
        Engine that recorded the run (manifest key ``engine``; ``offline`` when absent,
        ``graph`` for the live ROS graph).
    mode : str or None
        Time mode of a graph run (manifest key ``mode``, e.g. ``lockstep``), else None.
    reference : bool or None
        Manifest key ``reference``: the experiment's ideal-link reference run (no delay,
        jitter or loss); None when the description has no such key.
    link : str or None
        The run's link (manifest ``config.link``: model, delay, jitter, loss and seed of
        both directions) as canonical JSON; None when the description has none. Runs on the
        same link differ only in their compensation.
    own_copy : bool
        The compensator's model copy has parameters of its own (manifest
        ``config.compensator.model_copy``, e.g. a mismatch draw).
    summary : Mapping or None
        The manifest entry's ``summary`` (the engine's metrics of the run), None without.
    """

    run_id: str
    bag: Path | None
    delay_s: tuple[float, float]
    compensator: str
    lam: float | None
    engine: str = 'offline'
    mode: str | None = None
    reference: bool | None = None
    link: str | None = None
    own_copy: bool = False
    summary: Mapping[str, Any] | None = field(default=None, compare=False, repr=False)

    @property
    def delay_label(self) -> str:
        """Delay as a column label, e.g. ``250 ms`` or ``250/400 ms``."""
        d1, d2 = (round(x * 1000) for x in self.delay_s)
        return f'{d1} ms' if d1 == d2 else f'{d1}/{d2} ms'

    @property
    def config_label(self) -> str:
        """Compensator and gain as a row label, e.g. ``sliding λ=0.5``; ``(own copy)``
        marks a model copy with parameters of its own."""
        label = self.compensator if self.lam is None else f'{self.compensator} λ={self.lam:g}'
        return f'{label} (own copy)' if self.own_copy else label

    @property
    def is_reference(self) -> bool:
        """True for a no-delay run (the marked reference is :attr:`RunSet.reference`)."""
        return self.delay_s == (0.0, 0.0)


@dataclass(frozen=True)
class Run:
    """A run with its decoded topics and its signals on the run's own time base.

    Attributes
    ----------
    spec : RunSpec
        Configuration.
    topics : Mapping[str, TopicData]
        Decoded topics.
    t0_ns : int
        First ``header.stamp`` of the vehicle state [ns]; time zero of the run.
    """

    spec: RunSpec
    topics: Mapping[str, TopicData]
    t0_ns: int

    def time_s(self, topic: str) -> np.ndarray:
        """Sample times of a topic relative to :attr:`t0_ns` [s]."""
        return (self.topics[topic].stamp_ns - self.t0_ns) * 1e-9

    def series(self, topic: str, name: str) -> tuple[np.ndarray, np.ndarray]:
        """``(time [s], values)`` of one field."""
        return self.time_s(topic), self.topics[topic].fields[name]


@dataclass(frozen=True)
class RunSet:
    """Runs that belong together, with the study matrix resolved.

    Attributes
    ----------
    runs : tuple[Run, ...]
        All runs in description order.
    period_s : float
        Recording period [s] (median spacing of the vehicle state stamps).
    span_s : tuple[float, float]
        Common time span of all runs [s].
    """

    runs: tuple[Run, ...]
    period_s: float
    span_s: tuple[float, float]
    by_id: dict[str, Run] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, 'by_id', {r.spec.run_id: r for r in self.runs})

    @property
    def reference(self) -> Run:
        """The reference run of every ``p_n`` and check.

        The run the manifest marks as the experiment's ideal-link reference, else the
        first run without delay and compensation, else any no-delay run.
        """
        return self.by_id[reference_spec([r.spec for r in self.runs]).run_id]

    @property
    def delays(self) -> list[tuple[float, float]]:
        """Non-zero delays, sorted."""
        return sorted({r.spec.delay_s for r in self.runs if not r.spec.is_reference})

    def uncompensated(self, delay_s: tuple[float, float], link: str | None = None) -> Run:
        """The run without compensation at a delay: the one on ``link`` when there is one
        (:func:`same_link`), else the first at that delay."""
        return self.by_id[same_link([r.spec for r in self.runs], delay_s, link).run_id]

    def grid(self, period_s: float | None = None) -> np.ndarray:
        """Common time grid [s] over :attr:`span_s`.

        Spacing ``period_s`` (default the recording period).
        """
        step = self.period_s if period_s is None else period_s
        if not (step > 0 and np.isfinite(step)):
            raise ParameterError('grid_period_s', period_s, 's', 'a positive finite number')
        start, stop = self.span_s
        n = int(np.floor((stop - start) / step + 1e-9)) + 1
        return start + step * np.arange(n)

    def resampled(self, run: Run, signal: str, grid: np.ndarray) -> np.ndarray:
        """A signal of :data:`SIGNALS` linearly interpolated onto ``grid``."""
        topic, name, _ = SIGNALS[signal]
        t, v = run.series(topic, name)
        return np.interp(grid, t, v)


def reference_spec(specs: Sequence[RunSpec]) -> RunSpec:
    """The reference of every ``p_n`` and check among ``specs`` (:attr:`RunSet.reference`).

    Raises
    ------
    RunSetError
        No run without delay.
    """
    marked = [s for s in specs if s.reference]
    refs = [s for s in specs if s.is_reference]
    plain = [s for s in refs if s.compensator == 'none']
    if not (marked or refs):
        msg = 'no no-delay (0 ms) reference run among ' + ', '.join(s.run_id for s in specs)
        raise RunSetError(msg)
    return (marked or plain or refs)[0]


def same_link(specs: Sequence[RunSpec], delay_s: tuple[float, float], link: str | None) -> RunSpec:
    """The uncompensated run that normalises ``p_n`` of the runs at ``delay_s`` on ``link``.

    With several uncompensated runs at one delay (seeds, jitter or loss variants of a
    Monte-Carlo sweep) it is the one on the same link (the same jitter, loss and seeds,
    :attr:`RunSpec.link`), so that ``p_n`` compares the compensator with no compensation on
    the same realisation of the link; without link information, or without such a run, the
    first uncompensated run at the delay.

    Raises
    ------
    RunSetError
        No uncompensated run at ``delay_s``.
    """
    plain = [s for s in specs if s.delay_s == delay_s and s.compensator == 'none']
    if not plain:
        msg = f'no uncompensated run for delay {delay_s} s'
        raise RunSetError(msg)
    pick = next((s for s in plain if link is not None and s.link == link), plain[0])
    return pick


def _delay_pair(value: object, where: str) -> tuple[float, float]:
    if isinstance(value, dict):
        try:
            pair = (float(value[SITE1_TO_SITE2]), float(value[SITE2_TO_SITE1]))
        except (KeyError, TypeError, ValueError):
            msg = f'{where}: delay_s must be a number or {{site1_to_site2: s, site2_to_site1: s}}'
            raise RunSetError(msg) from None
    else:
        try:
            pair = (float(value), float(value))  # type: ignore[arg-type]
        except (TypeError, ValueError):
            msg = f'{where}: delay_s must be a number or {{site1_to_site2: s, site2_to_site1: s}}'
            raise RunSetError(msg) from None
    if not all(np.isfinite(x) and x >= 0 for x in pair):
        msg = f'{where}: delay_s = {value!r} must be >= 0 [s]'
        raise RunSetError(msg)
    return (round(pair[0], 6), round(pair[1], 6))


def description_file(directory: str | Path, runs_file: str | Path | None = None) -> Path:
    """The file describing the runs: ``runs_file``, else ``manifest.json`` in ``directory``,
    else ``runs.yaml``/``runs.yml``/``runs.json`` there.

    Raises
    ------
    RunSetError
        If there is none (or ``runs_file`` does not exist).
    """
    directory = Path(directory)
    if runs_file is None:
        names = ('manifest.json', 'runs.yaml', 'runs.yml', 'runs.json')
        found = [directory / n for n in names if (directory / n).is_file()]
        if not found:
            msg = (
                f'{directory}: no manifest.json and no run description '
                '(runs.yaml, runs.yml, runs.json)'
            )
            raise RunSetError(msg)
        return found[0]
    path = Path(runs_file)
    if not path.is_file():
        msg = f'run description {path} does not exist'
        raise RunSetError(msg)
    return path


def load_run_specs(directory: str | Path, runs_file: str | Path | None = None) -> list[RunSpec]:
    """Run configurations of a results directory.

    Parameters
    ----------
    directory : str or pathlib.Path
        Results directory.
    runs_file : str or pathlib.Path or None
        Run description (YAML or JSON); default ``manifest.json`` in ``directory``, else
        ``runs.yaml``/``runs.yml``/``runs.json`` there.

    Returns
    -------
    list[RunSpec]
        Runs in file order.

    Raises
    ------
    RunSetError
        If no description is found or an entry is malformed.
    """
    path = description_file(directory, runs_file)
    try:
        text = path.read_text()
        if path.suffix == '.json':
            data = json.loads(text)
        else:
            data = yaml.safe_load(text)
    except (OSError, ValueError) as err:
        msg = f'{path}: cannot be parsed: {err}'
        raise RunSetError(msg) from None
    except Exception as err:  # noqa: BLE001  (yaml raises its own error hierarchy)
        msg = f'{path}: cannot be parsed: {err}'
        raise RunSetError(msg) from None
    entries = data.get('runs') if isinstance(data, dict) else None
    if not isinstance(entries, list) or not entries:
        msg = f'{path}: must contain a non-empty list "runs"'
        raise RunSetError(msg)
    specs: list[RunSpec] = []
    for i, entry in enumerate(entries):
        where = f'{path.name} runs[{i}]'
        if not isinstance(entry, dict) or 'id' not in entry:
            msg = f'{where}: needs at least id, delay_s and compensator'
            raise RunSetError(msg)
        run_id = str(entry['id'])
        where = f'{path.name} run {run_id}'
        for key in ('delay_s', 'compensator'):
            if key not in entry:
                msg = f'{where}: missing {key}'
                raise RunSetError(msg)
        lam = entry.get('lambda')
        comp = str(entry['compensator'])
        bag = entry.get('bag', f'bags/{run_id}')
        config = entry.get('config') if isinstance(entry.get('config'), dict) else {}
        link = config.get('link')
        choice = config.get('compensator')
        specs.append(
            RunSpec(
                run_id=run_id,
                bag=None if bag is None else (path.parent / str(bag)).resolve(),
                delay_s=_delay_pair(entry['delay_s'], where),
                compensator=comp,
                lam=None if lam is None or comp == 'none' else float(lam),
                engine=str(entry.get('engine') or 'offline'),
                mode=None if entry.get('mode') is None else str(entry['mode']),
                reference=None if 'reference' not in entry else bool(entry['reference']),
                link=None if link is None else json.dumps(link, sort_keys=True),
                own_copy=isinstance(choice, dict) and bool(choice.get('model_copy')),
                summary=entry.get('summary') if isinstance(entry.get('summary'), dict) else None,
            )
        )
    ids = [s.run_id for s in specs]
    if len(set(ids)) != len(ids):
        msg = f'{path}: duplicate run ids {sorted({x for x in ids if ids.count(x) > 1})}'
        raise RunSetError(msg)
    return specs


def load_runs(
    specs: Sequence[RunSpec],
    request: Mapping[str, Sequence[str]] | None = None,
    require_matrix: bool = True,
) -> RunSet:
    """Read the bags of the runs and check that they belong together.

    Checks: a no-delay reference exists; every delay has an uncompensated run; all runs
    have the same recording period (within 1e-6 relative), the same duration (within
    one period) and the same drive cycle (``/site1/driver/state`` reference speed equal
    within 1e-6 m/s on the common grid).

    Parameters
    ----------
    specs : Sequence[RunSpec]
        Runs to read.
    request : Mapping[str, Sequence[str]] or None
        Topics and fields to read, default :data:`REQUEST`.
    require_matrix : bool
        Check the study matrix (reference and uncompensated runs). False reads any
        non-empty subset of a study (e.g. the runs two directories have in common); the
        other checks then compare against the no-delay run if present, else the first run.

    Returns
    -------
    RunSet
        The runs with their common span.

    Raises
    ------
    BagError, TopicError
        If a bag cannot be read or lacks a topic.
    RunSetError
        If the runs do not belong together.
    """
    request = REQUEST if request is None else request
    if not specs:
        msg = 'no runs to read'
        raise RunSetError(msg)
    if require_matrix and not any(s.is_reference for s in specs):
        msg = 'no no-delay (0 ms) reference run among ' + ', '.join(s.run_id for s in specs)
        raise RunSetError(msg)
    for delay in sorted({s.delay_s for s in specs if not s.is_reference} if require_matrix else ()):
        if not any(s.delay_s == delay and s.compensator == 'none' for s in specs):
            label = next(s.delay_label for s in specs if s.delay_s == delay)
            msg = f'no uncompensated run (compensator none) for delay {label}'
            raise RunSetError(msg)
    runs: list[Run] = []
    for spec in specs:
        if spec.bag is None:
            msg = f'run {spec.run_id} has no bag (recorded with bags: false)'
            raise RunSetError(msg)
        if not spec.bag.exists():
            raise BagError(str(spec.bag), f'of run {spec.run_id} does not exist') from None
        topics = read_topics(spec.bag, request)
        runs.append(Run(spec, topics, int(topics[_TIME_TOPIC].stamp_ns[0])))

    periods = {}
    for run in runs:
        t = run.time_s(_TIME_TOPIC)
        if len(t) < 3:
            raise BagError(
                str(run.spec.bag), f'topic {_TIME_TOPIC}: fewer than 3 samples'
            ) from None
        periods[run.spec.run_id] = float(np.median(np.diff(t)))
    ref = next((r for r in runs if r.spec.is_reference), runs[0])
    period = periods[ref.spec.run_id]
    for rid, per in periods.items():
        if abs(per - period) > 1e-6 * period:
            msg = (
                f'run {rid} has recording period {per:g} s, '
                f'reference {ref.spec.run_id} has {period:g} s'
            )
            raise RunSetError(msg)
    ends = {r.spec.run_id: float(min(r.time_s(t)[-1] for t in request)) for r in runs}
    starts = {r.spec.run_id: float(max(r.time_s(t)[0] for t in request)) for r in runs}
    for rid, end in ends.items():
        if abs(end - ends[ref.spec.run_id]) > period * 1.5:
            msg = (
                f'run {rid} lasts {end:g} s, reference {ref.spec.run_id} lasts '
                f'{ends[ref.spec.run_id]:g} s (runs must cover the same cycle)'
            )
            raise RunSetError(msg)
    span = (max(starts.values()), min(ends.values()))
    runset = RunSet(tuple(runs), period, span)
    if '/site1/driver/state' in request:
        grid = runset.grid()
        t_ref, v_ref = ref.series('/site1/driver/state', 'reference_speed')
        base = np.interp(grid, t_ref, v_ref)
        for run in runs:
            t, v = run.series('/site1/driver/state', 'reference_speed')
            dev = float(np.max(np.abs(np.interp(grid, t, v) - base)))
            if dev > 1e-6:
                msg = (
                    f'run {run.spec.run_id} follows a different drive cycle than {ref.spec.run_id} '
                    f'(reference speed differs by up to {dev:.3g} m/s)'
                )
                raise RunSetError(msg)
    return runset
