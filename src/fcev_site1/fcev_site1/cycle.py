# SPDX-License-Identifier: Apache-2.0
"""Drive cycles of site 1: the shipped WLTC class 3b and CSV cycles.

The WLTC class 3b speed trace (UN GTR No. 15, Annex 1, class 3b table; 1 Hz,
1801 points for t = 0..1800 s) ships as ``fcev_site1/data/wltc_class3b.csv``.
Any other cycle is a CSV file with two columns, time [s] and speed [km/h]:

    # comment lines start with '#'
    time_s,speed_kmh
    0,0.0
    1,3.2

The header line is optional; time must increase strictly, speeds must be finite
and >= 0. :meth:`DriveCycle.on_grid` interpolates linearly onto the model grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from .errors import CycleError, ParameterError

__all__ = [
    'DriveCycle',
    'WLTC_CLASS3B_PHASES',
    'wltc_class3b',
    'load_cycle_csv',
    'load_cycle',
    'cycle_from_arrays',
    'reference_speed',
]

#: Phases of WLTC class 3b: (name, start [s], end [s]).
WLTC_CLASS3B_PHASES: tuple[tuple[str, float, float], ...] = (
    ('low', 0.0, 589.0),
    ('medium', 589.0, 1022.0),
    ('high', 1022.0, 1477.0),
    ('extra_high', 1477.0, 1800.0),
)

KMH_PER_MPS = 3.6


@dataclass(frozen=True)
class DriveCycle:
    """A speed trace ``v(t)``.

    Parameters
    ----------
    name : str
        Cycle name (``wltc_class3b`` or the file stem).
    time_s : ndarray
        Sample times [s], strictly increasing, starting at 0 or later.
    speed_mps : ndarray
        Speeds [m/s], >= 0.
    source : str
        Provenance (standard or file path).
    phases : tuple of (str, float, float)
        Named phases (name, start [s], end [s]); empty when unknown.
    """

    name: str
    time_s: np.ndarray
    speed_mps: np.ndarray
    source: str
    phases: tuple[tuple[str, float, float], ...] = ()

    @property
    def duration_s(self) -> float:
        """Time of the last sample [s]."""
        return float(self.time_s[-1])

    @property
    def max_speed_mps(self) -> float:
        """Maximum speed [m/s]."""
        return float(self.speed_mps.max())

    def distance_m(self, start_s: float | None = None, end_s: float | None = None) -> float:
        """Distance of the piecewise-linear trace between two times [m].

        Parameters
        ----------
        start_s, end_s : float, optional
            Integration bounds [s]; default the whole cycle.
        """
        t0 = float(self.time_s[0]) if start_s is None else float(start_s)
        t1 = self.duration_s if end_s is None else float(end_s)
        inner = (self.time_s > t0) & (self.time_s < t1)
        t = np.concatenate(([t0], self.time_s[inner], [t1]))
        v = np.interp(t, self.time_s, self.speed_mps)
        return float(np.trapezoid(v, t))

    def phase_distances_m(self) -> dict[str, float]:
        """Distance per named phase [m]."""
        return {name: self.distance_m(a, b) for name, a, b in self.phases}

    def speed_at(self, t_s: np.ndarray | float) -> np.ndarray:
        """Linearly interpolated speed [m/s] (held at the ends)."""
        return np.interp(t_s, self.time_s, self.speed_mps)

    def on_grid(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Interpolate onto the model grid ``t_k = k dt`` from 0 to the duration.

        Parameters
        ----------
        dt_s : float
            Step of the model [s].

        Returns
        -------
        t_s : ndarray
            Grid times ``k dt`` [s], ``k = 0 .. floor(duration / dt)``.
        v_mps : ndarray
            Reference speed on the grid [m/s].
        """
        if (
            isinstance(dt_s, bool)
            or not isinstance(dt_s, (int, float))
            or not (math.isfinite(dt_s) and 0.0 < dt_s <= self.duration_s)
        ):
            raise ParameterError('dt_s', dt_s, 's', f'a number in (0, {self.duration_s:g}]')
        n = int(math.floor(self.duration_s / dt_s + 1e-9)) + 1
        t = np.arange(n) * float(dt_s)
        return t, self.speed_at(t)


def reference_speed(
    cycle: DriveCycle,
    dt_s: float,
    start_s: float | None = None,
    end_s: float | None = None,
    *,
    names: tuple[str, str, str] = ('start_s', 'end_s', 'dt_s'),
) -> np.ndarray:
    """Reference speed ``v_ref(t_k)`` of a cycle segment on the step grid [m/s].

    Parameters
    ----------
    cycle : DriveCycle
        The drive cycle.
    dt_s : float
        Step [s].
    start_s : float, optional
        Segment start [s]; default the cycle's first sample time.
    end_s : float, optional
        Segment end [s], cut to the cycle's end; default the cycle's end.
    names : tuple of str
        Names of the start, the end and the step in the caller's configuration, for the
        error message (e.g. ``("cycle.start_s", "cycle.end_s", "step_s")``).

    Returns
    -------
    ndarray
        ``v_ref(t_k)``, ``t_k = start + k dt``, ``k = 0 .. n_steps`` (float64). A site
        steps ``k = 0 .. n_steps - 1`` and reads ``v_ref(t_{k+1})`` for the driver's
        feed-forward.

    Raises
    ------
    ParameterError
        The segment is shorter than one step.

    Notes
    -----
    The whole cycle from 0 is :meth:`DriveCycle.on_grid`; a segment has
    ``floor((end - start) / dt + 1e-9) + 1`` points.
    """
    start = float(cycle.time_s[0]) if start_s is None else float(start_s)
    end = cycle.duration_s if end_s is None else min(float(end_s), cycle.duration_s)
    if end - start < dt_s:
        raise ParameterError(
            names[1],
            end_s,
            's',
            f'a number > {names[0]} + {names[2]} (the cycle ends at {cycle.duration_s:g} s)',
        )
    if start == 0.0 and end == cycle.duration_s:
        return np.ascontiguousarray(cycle.on_grid(dt_s)[1], dtype=np.float64)
    n = int(math.floor((end - start) / dt_s + 1e-9)) + 1
    return np.ascontiguousarray(cycle.speed_at(start + np.arange(n) * dt_s), dtype=np.float64)


def cycle_from_arrays(
    name: str,
    time_s: np.ndarray,
    speed_kmh: np.ndarray,
    source: str = '<array>',
    phases: tuple[tuple[str, float, float], ...] = (),
) -> DriveCycle:
    """Validate a trace given in km/h and build a :class:`DriveCycle`.

    Parameters
    ----------
    name : str
        Cycle name.
    time_s : array_like
        Sample times [s].
    speed_kmh : array_like
        Speeds [km/h].
    source : str
        Provenance, used in error messages.
    phases : tuple, optional
        Named phases (name, start [s], end [s]).

    Raises
    ------
    CycleError
        Fewer than two samples, non-finite values, time not strictly increasing,
        negative time or negative speed (the message names the 0-based sample).
    """
    t = np.asarray(time_s, dtype=float)
    v = np.asarray(speed_kmh, dtype=float)
    if t.ndim != 1 or t.shape != v.shape or t.size < 2:
        raise CycleError(source, None, 'needs at least two samples of (time s, speed km/h)')
    _check_samples(t, v, source, lambda i: None, lambda i: f'sample {i}: ')
    return DriveCycle(name, t, v / KMH_PER_MPS, source, phases)


def _check_samples(t, v, source, line_of, label_of) -> None:
    bad = ~np.isfinite(t) | ~np.isfinite(v)
    if bad.any():
        i = int(np.argmax(bad))
        raise CycleError(source, line_of(i), f'{label_of(i)}time and speed must be finite numbers')
    if t[0] < 0.0:
        raise CycleError(source, line_of(0), f'{label_of(0)}time {t[0]:g} s must be >= 0')
    dec = np.diff(t) <= 0.0
    if dec.any():
        i = int(np.argmax(dec)) + 1
        raise CycleError(
            source,
            line_of(i),
            f'{label_of(i)}time {t[i]:g} s does not increase (previous {t[i - 1]:g} s)',
        )
    neg = v < 0.0
    if neg.any():
        i = int(np.argmax(neg))
        raise CycleError(source, line_of(i), f'{label_of(i)}speed {v[i]:g} km/h must be >= 0')


def _parse_csv(text: str, source: str) -> tuple[np.ndarray, np.ndarray, list[int]]:
    times: list[float] = []
    speeds: list[float] = []
    lines: list[int] = []
    header_allowed = True
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith('#'):
            continue
        cells = [c.strip() for c in line.split(',')]
        if len(cells) != 2:
            raise CycleError(
                source,
                number,
                f'expected 2 comma-separated columns (time s, speed km/h), got {len(cells)}',
            )
        try:
            t, v = float(cells[0]), float(cells[1])
        except ValueError:
            if header_allowed:
                header_allowed = False
                continue
            raise CycleError(source, number, f'not a number: {line!r}') from None
        header_allowed = False
        times.append(t)
        speeds.append(v)
        lines.append(number)
    return np.array(times), np.array(speeds), lines


def load_cycle_csv(
    path: str | Path,
    name: str | None = None,
    phases: tuple[tuple[str, float, float], ...] = (),
) -> DriveCycle:
    """Read and validate a CSV cycle (time s, speed km/h).

    Parameters
    ----------
    path : str or Path
        CSV file; ``#`` lines are comments, one optional header line.
    name : str, optional
        Cycle name; default the file stem.
    phases : tuple, optional
        Named phases (name, start [s], end [s]).

    Raises
    ------
    CycleError
        Unreadable file or a malformed line; the message names file and line.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding='utf-8')
    except OSError as exc:
        raise CycleError(str(path), None, f'cannot read cycle file ({exc.strerror})') from None
    return _cycle_from_text(text, str(path), name or path.stem, phases)


def _cycle_from_text(text: str, source: str, name: str, phases) -> DriveCycle:
    t, v, lines = _parse_csv(text, source)
    if t.size < 2:
        raise CycleError(source, None, 'needs at least two samples of (time s, speed km/h)')
    _check_samples(t, v, source, lambda i: lines[i], lambda i: '')
    return DriveCycle(name, t, v / KMH_PER_MPS, source, phases)


def wltc_class3b() -> DriveCycle:
    """The WLTC class 3b cycle shipped with the package (UN GTR No. 15, Annex 1).

    Returns
    -------
    DriveCycle
        1801 samples at 1 Hz, 1800 s, 23.27 km, 131.3 km/h maximum, with the
        phases of :data:`WLTC_CLASS3B_PHASES`.
    """
    data = resources.files('fcev_site1').joinpath('data', 'wltc_class3b.csv')
    text = data.read_text(encoding='utf-8')
    source = 'UN GTR No. 15, Annex 1, WLTC class 3b (fcev_site1/data/wltc_class3b.csv)'
    return _cycle_from_text(text, source, 'wltc_class3b', WLTC_CLASS3B_PHASES)


def load_cycle(name_or_path: str | Path) -> DriveCycle:
    """``wltc_class3b`` (the shipped cycle) or the path of a CSV cycle."""
    if str(name_or_path) == 'wltc_class3b':
        return wltc_class3b()
    return load_cycle_csv(name_or_path)
