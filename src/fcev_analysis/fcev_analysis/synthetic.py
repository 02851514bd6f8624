"""Synthetic results directories for the analysis tests and the benchmark.

A compact co-simulation of the distributed FCEV loop (docs/models.md) produces a
results directory with the layout of ``docs/design.md`` ("Bag layout"): a
``manifest.json`` and one rosbag2 MCAP bag (storage version 9, message definitions
stored) per run with all topics of the design's table. It exists so that the analysis
can be exercised on realistic data before the offline engine writes real bags; it is
not a substitute for the site models.

Model (explicit Euler at ``step_s``, one recording per step):

- drive cycle: a deterministic sequence of trips (accelerate, cruise, brake, idle) with
  speeds up to 33 m/s, smoothed;
- driver (site 1): PI controller with feed-forward on the received or estimated vehicle
  speed, torque limited to +-1000 N*m;
- motors (site 2): torque = the received or estimated demand within +-1000 N*m;
- vehicle (site 2): m*delta*dv/dt = T*i*eta_t/r - m*g*f*[v>0] - 0.5*rho*Cd*A*v^2 with the
  default parameters of docs/models.md, Vehicle; motor electrical power T*omega/eta
  (driving), T*omega*eta (regeneration), eta = 0.9;
- sources (site 1): the fuel cell follows the received power request within
  [300, 6000] W at 800 W/s; the battery supplies the rest within [-45, 500] A at 360 V; SOC by coulomb counting at
  a 360 V pack (46 Ah); hydrogen from Faraday's law with a 40-cell stack whose cell
  voltage is 1.037 V - 0.0009 Ohm * I, plus 2 % purge;
- link: constant one-way delay in both directions, exchange at step boundaries
  (a site sees the other's output of step k-1-D, D = delay/step);
- compensator ``sliding``: dx/dt(t) = x_d'(t - t_d) - lambda*(x(t - t_d) - x_d(t - t_d))
  on every received signal; ``none``: zero-order hold of the newest received sample.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from fcev_common.contract import DIRECTION_NAMES, SITE1_TO_SITE2

from .bags import encode_fixed, fcev_typestore

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

__all__ = [
    'SyntheticRun',
    'TopicSeries',
    'default_matrix',
    'simulate',
    'write_bag',
    'write_results',
]

_G = 9.81
_F = 96485.33212
_M_H2 = 2.01588e-3


@dataclass(frozen=True)
class SyntheticRun:
    """One configuration of the synthetic matrix.

    Attributes
    ----------
    run_id : str
        Run identifier, e.g. ``d250_sliding_l1``.
    delay_s : float
        One-way delay in both directions [s].
    compensator : str
        ``none`` or ``sliding``.
    lam : float
        Observer gain lambda [1/s] (0 for ``none``).
    """

    run_id: str
    delay_s: float
    compensator: str
    lam: float = 0.0


@dataclass(frozen=True)
class TopicSeries:
    """Messages of one topic to be written to a bag.

    Attributes
    ----------
    msgtype : str
        Message type.
    stamp_ns : numpy.ndarray
        Header stamps [ns].
    log_ns : numpy.ndarray
        Bag log times [ns].
    values : Mapping[str, numpy.ndarray]
        Primitive field values by dotted path (without the header).
    strings : Mapping[str, str]
        Constant string fields.
    """

    msgtype: str
    stamp_ns: np.ndarray
    log_ns: np.ndarray
    values: Mapping[str, np.ndarray]
    strings: Mapping[str, str]


def default_matrix() -> list[SyntheticRun]:
    """The default study matrix: delays {0, 250, 400, 500} ms x {none, sliding 0.5/1/1.5}.

    Returns
    -------
    list[SyntheticRun]
        16 runs; the 0 ms runs with a compensator equal the reference numerically.
    """
    runs = []
    for delay_ms in (0, 250, 400, 500):
        runs.append(SyntheticRun(f'd{delay_ms}_none', delay_ms / 1000, 'none'))
        for lam in (0.5, 1.0, 1.5):
            runs.append(SyntheticRun(f'd{delay_ms}_sliding_l{lam:g}', delay_ms / 1000, 'sliding', lam))
    return runs


def _cycle(n: int, step_s: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    speed = np.zeros(n)
    k = int(20 / step_s)
    while k < n:
        top = rng.uniform(8.0, 33.0)
        acc = rng.uniform(0.6, 1.4)
        dec = rng.uniform(0.6, 1.2)
        cruise = rng.uniform(20.0, 120.0)
        idle = rng.uniform(5.0, 30.0)
        n_acc, n_cru, n_dec = int(top / acc / step_s), int(cruise / step_s), int(top / dec / step_s)
        seg = np.concatenate(
            [np.linspace(0, top, n_acc), np.full(n_cru, top), np.linspace(top, 0, n_dec), np.zeros(int(idle / step_s))]
        )
        seg = seg[: n - k]
        speed[k : k + len(seg)] = seg
        k += len(seg)
    width = max(1, int(8.0 / step_s))
    kernel = np.ones(width) / width
    return np.clip(np.convolve(speed, kernel, mode='same'), 0.0, None)


def simulate(
    runs: Sequence[SyntheticRun], duration_s: float = 1800.0, step_s: float = 0.1, seed: int = 1
) -> dict[str, dict[str, TopicSeries]]:
    """Simulate every run of the matrix at once.

    Parameters
    ----------
    runs : Sequence[SyntheticRun]
        Configurations.
    duration_s : float
        Run length [s].
    step_s : float
        Step and recording period [s].
    seed : int
        Seed of the drive cycle.

    Returns
    -------
    dict[str, dict[str, TopicSeries]]
        Per run id, per topic, the messages to write.
    """
    n = round(duration_s / step_s) + 1
    b = len(runs)
    dly = np.array([round(r.delay_s / step_s) for r in runs], dtype=np.int64)
    lam = np.array([r.lam if r.compensator == 'sliding' else 0.0 for r in runs])
    obs = np.array([r.compensator == 'sliding' for r in runs])
    v_ref = _cycle(n, step_s, seed)
    a_ref = np.gradient(v_ref, step_s)
    m, delta, f, cd, area, rho, r_w, eta_t, eta_m = 1600.0, 1.05, 0.01, 0.35, 2.8, 1.2, 0.3, 0.92, 0.9
    t_max, kp, ki = 1000.0, 150.0, 5.0
    hist = int(dly.max()) + 3
    idx = np.arange(b)

    # Outputs per step: site 1 (torque_demand, source_power), site 2 (speed, power_request).
    out1 = np.zeros((n, 2, b))
    out2 = np.zeros((n, 2, b))
    est1 = np.zeros((n, 2, b))  # site 2's estimate of site 1's outputs
    est2 = np.zeros((n, 2, b))  # site 1's estimate of site 2's outputs
    xhat1 = np.zeros((n + 1, 2, b))
    xhat2 = np.zeros((n + 1, 2, b))
    v = np.zeros(b)
    dist = np.zeros(b)
    integ = np.zeros(b)
    p_fc = np.full(b, 300.0)
    soc = np.full(b, 0.7)
    h2 = np.zeros(b)
    rec = {k: np.zeros((n, b)) for k in (
        'v', 'acc', 'dist', 'brake', 'torque', 'omega', 'p_el', 'p_supply', 'bus_err', 'p_fc', 'p_cmd',
        'u_fc', 'i_fc', 'h2_flow', 'h2', 'eff_fc', 'p_bat', 'i_bat', 'u_bat', 'soc', 'temp', 't_dem', 'v_fb')}
    bus_err = np.zeros(b)
    n_cells, e0, r_cell = 40, 1.037, 0.0009

    def received(out: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        j = k - 1 - dly
        cur = np.where(j[None, :] >= 0, out[np.maximum(j, 0), :, idx].T, 0.0)
        jp = j - 1
        prev = np.where(jp[None, :] >= 0, out[np.maximum(jp, 0), :, idx].T, 0.0)
        return cur, prev

    def observe(xhat: np.ndarray, out: np.ndarray, k: int) -> np.ndarray:
        cur, prev = received(out, k)
        deriv = (cur - prev) / step_s
        jd = k - 1 - dly
        past = np.where(jd[None, :] >= 0, xhat[np.maximum(jd, 0), :, idx].T, 0.0)
        xhat[k + 1] = np.where(obs, xhat[k] + step_s * (deriv - lam * (past - cur)), cur)
        return np.where(obs, xhat[k], cur)

    for k in range(n):
        # Site 1 receives / estimates site 2's outputs.
        rx2 = observe(xhat2, out2, k)
        est2[k] = rx2
        v_fb, p_req = rx2[0], rx2[1]
        err = v_ref[k] - v_fb
        ff = (m * delta * a_ref[k] + m * _G * f * (v_ref[k] > 0) + 0.5 * rho * cd * area * v_ref[k] ** 2) * r_w
        t_dem = np.clip(ff + kp * err + ki * integ, -t_max, t_max)
        integ += err * step_s * (np.abs(t_dem) < t_max)
        p_cmd = np.clip(p_req, 300.0, 6000.0)
        p_fc = np.clip(p_cmd, p_fc - 800.0 * step_s, p_fc + 800.0 * step_s)
        i_fc = (e0 - np.sqrt(e0**2 - 4 * r_cell * p_fc / n_cells)) / (2 * r_cell)
        u_fc = n_cells * (e0 - r_cell * i_fc)
        h2_flow = 1.02 * n_cells * i_fc / (2 * _F) * _M_H2
        p_bat = np.clip(p_req - p_fc, -45.0 * 360.0, 500.0 * 360.0)
        u_bat = 100 * (3.3 + 0.9 * soc) - 0.05 * p_bat / 360.0
        i_bat = p_bat / u_bat
        out1[k, 0], out1[k, 1] = t_dem, p_fc + p_bat
        for key, val in (('t_dem', t_dem), ('v_fb', v_fb), ('p_fc', p_fc), ('p_cmd', p_cmd), ('u_fc', u_fc),
                         ('i_fc', i_fc), ('h2_flow', h2_flow), ('h2', h2), ('p_bat', p_bat), ('i_bat', i_bat),
                         ('u_bat', u_bat), ('soc', soc)):
            rec[key][k] = val
        rec['eff_fc'][k] = p_fc / (h2_flow * 1.2e8)
        rec['temp'][k] = 298.15 + 0.002 * np.abs(i_bat)
        # Site 2 receives / estimates site 1's outputs.
        rx1 = observe(xhat1, out1, k)
        est1[k] = rx1
        torque, p_sup = np.clip(rx1[0], -t_max, t_max), rx1[1]
        omega = v / r_w
        p_el = np.where(torque >= 0, torque * omega / eta_m, torque * omega * eta_m)
        resist = m * _G * f * (v > 0) + 0.5 * rho * cd * area * v**2
        f_drive = np.where(torque >= 0, torque * eta_t, torque / eta_t) / r_w
        acc = (f_drive - resist) / (m * delta)
        brake = np.where((v <= 0) & (acc < 0), -acc * m * delta, 0.0)
        acc = np.where((v <= 0) & (acc < 0), 0.0, acc)
        out2[k, 0], out2[k, 1] = v, p_el
        for key, val in (('v', v), ('acc', acc), ('dist', dist), ('brake', brake), ('torque', torque),
                         ('omega', omega), ('p_el', p_el), ('p_supply', p_sup), ('bus_err', bus_err)):
            rec[key][k] = val
        # Integrate.
        bus_err = bus_err + (p_el - p_sup) * step_s
        dist = dist + v * step_s
        v = np.maximum(v + acc * step_s, 0.0)
        h2 = h2 + h2_flow * step_s
        soc = soc - i_bat * step_s / (46.0 * 3600.0)

    stamp = np.arange(n, dtype=np.int64) * round(step_s * 1e9)
    result: dict[str, dict[str, TopicSeries]] = {}
    for i, run in enumerate(runs):
        d_ns = int(dly[i]) * round(step_s * 1e9)
        col = {k: val[:, i] for k, val in rec.items()}
        s1c, s2c = 'fcev_msgs/msg/Site1Coupling', 'fcev_msgs/msg/Site2Coupling'
        seq = np.arange(n, dtype=np.uint64)
        est_log = np.maximum(stamp - round(step_s * 1e9), 0)
        topics = {
            '/site1/coupling/out': TopicSeries(s1c, stamp, stamp, {'seq': seq, 'torque_demand': out1[:, 0, i],
                                                                 'source_power': out1[:, 1, i]}, {}),
            '/site2/coupling/in': TopicSeries(s1c, stamp, stamp + d_ns, {'seq': seq, 'torque_demand': out1[:, 0, i],
                                                                       'source_power': out1[:, 1, i]}, {}),
            '/site2/coupling/estimate': TopicSeries(s1c, stamp, est_log, {'seq': seq, 'torque_demand': est1[:, 0, i],
                                                                        'source_power': est1[:, 1, i]}, {}),
            '/site2/coupling/out': TopicSeries(s2c, stamp, stamp, {'seq': seq, 'vehicle_speed': out2[:, 0, i],
                                                                 'power_request': out2[:, 1, i]}, {}),
            '/site1/coupling/in': TopicSeries(s2c, stamp, stamp + d_ns, {'seq': seq, 'vehicle_speed': out2[:, 0, i],
                                                                       'power_request': out2[:, 1, i]}, {}),
            '/site1/coupling/estimate': TopicSeries(s2c, stamp, est_log, {'seq': seq, 'vehicle_speed': est2[:, 0, i],
                                                                        'power_request': est2[:, 1, i]}, {}),
            '/site1/fuel_cell/state': TopicSeries('fcev_msgs/msg/FuelCellState', stamp, stamp, {
                'stack_voltage': col['u_fc'], 'current': col['i_fc'], 'power': col['p_fc'],
                'power_command': col['p_cmd'], 'h2_mass_flow': col['h2_flow'], 'h2_consumed': col['h2'],
                'efficiency': col['eff_fc']}, {'header.frame_id': 'fuel_cell'}),
            '/site1/battery/state': TopicSeries('sensor_msgs/msg/BatteryState', stamp, stamp, {
                'voltage': col['u_bat'], 'temperature': col['temp'] - 273.15, 'current': -col['i_bat'],
                'charge': col['soc'] * 46.0, 'capacity': np.full(n, 46.0), 'design_capacity': np.full(n, 46.0),
                'percentage': col['soc'], 'power_supply_status': np.full(n, 2, dtype=np.uint8),
                'power_supply_health': np.full(n, 1, dtype=np.uint8),
                'power_supply_technology': np.full(n, 2, dtype=np.uint8), 'present': np.ones(n, dtype=np.uint8)},
                {'header.frame_id': 'battery', 'location': 'site1', 'serial_number': 'pack-100s20p'}),
            '/site1/battery/power': TopicSeries('fcev_msgs/msg/BatteryPower', stamp, stamp, {
                'power': col['p_bat'], 'current': col['i_bat'], 'temperature': col['temp']},
                {'header.frame_id': 'battery'}),
            '/site1/driver/state': TopicSeries('fcev_msgs/msg/DriverState', stamp, stamp, {
                'reference_speed': v_ref, 'torque_demand': col['t_dem'], 'feedback_speed': col['v_fb']}, {}),
            '/site2/motor/state': TopicSeries('fcev_msgs/msg/MotorState', stamp, stamp, {
                'torque': col['torque'], 'speed': col['omega'], 'electrical_power': col['p_el'],
                'efficiency': np.full(n, eta_m), 'supply_power': col['p_supply'],
                'bus_energy_error': col['bus_err']}, {'header.frame_id': 'motors'}),
            '/site2/vehicle/state': TopicSeries('fcev_msgs/msg/VehicleState', stamp, stamp, {
                'speed': col['v'], 'acceleration': col['acc'], 'distance': col['dist'],
                'brake_force': col['brake']}, {'header.frame_id': 'base_link'}),
        }
        slow = stamp[:: max(1, round(1.0 / step_s))]
        topics['/link/statistics'] = TopicSeries('fcev_msgs/msg/LinkStatistics', slow, slow, {
            'received': np.arange(len(slow), dtype=np.uint64) * 10, 'delivered': np.arange(len(slow), dtype=np.uint64) * 10,
            'delay_last': np.full(len(slow), run.delay_s), 'delay_mean': np.full(len(slow), run.delay_s),
            'delay_min': np.full(len(slow), run.delay_s), 'delay_max': np.full(len(slow), run.delay_s),
            'delay_p99': np.full(len(slow), run.delay_s)}, {'direction': SITE1_TO_SITE2})
        topics['/diagnostics'] = TopicSeries('diagnostic_msgs/msg/DiagnosticArray', slow, slow, {}, {})
        result[run.run_id] = topics
    return result


def write_bag(path: str | Path, topics: Mapping[str, TopicSeries], storage: str = 'mcap',
              with_definitions: bool = True) -> Path:
    """Write topics to a rosbag2 bag (storage version 9) with rosbags' Writer.

    Parameters
    ----------
    path : str or pathlib.Path
        Bag directory to create (must not exist).
    topics : Mapping[str, TopicSeries]
        Messages per topic. ``diagnostic_msgs/msg/DiagnosticArray`` messages carry one
        ``DiagnosticStatus`` (level OK) and are serialized with rosbags.
    storage : str
        ``mcap`` or ``sqlite3``.
    with_definitions : bool
        Keep the message definitions in the bag; False (sqlite3 only) deletes them
        afterwards, as in bags of older recorders.

    Returns
    -------
    pathlib.Path
        The bag directory.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: PLC0415

    store = fcev_typestore()
    path = Path(path)
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    if not with_definitions and storage == 'mcap':
        msg = 'write_bag: with_definitions=False needs storage sqlite3'
        raise ValueError(msg)
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        items = []
        for topic, series in topics.items():
            conn = writer.add_connection(topic, series.msgtype, typestore=store)
            n = len(series.stamp_ns)
            if series.msgtype == 'diagnostic_msgs/msg/DiagnosticArray':
                cls = store.types
                payloads = []
                for st in series.stamp_ns:
                    msg = cls['diagnostic_msgs/msg/DiagnosticArray'](
                        header=cls['std_msgs/msg/Header'](
                            stamp=cls['builtin_interfaces/msg/Time'](sec=int(st // 10**9), nanosec=int(st % 10**9)),
                            frame_id=''),
                        status=[cls['diagnostic_msgs/msg/DiagnosticStatus'](
                            level=0, name='link', message='ok', hardware_id='site1',
                            values=[cls['diagnostic_msgs/msg/KeyValue'](key='delay', value='constant')])])
                    payloads.append(bytes(store.serialize_cdr(msg, series.msgtype)))
            else:
                vals = dict(series.values)
                vals['header.stamp.sec'] = (series.stamp_ns // 10**9).astype(np.int32)
                vals['header.stamp.nanosec'] = (series.stamp_ns % 10**9).astype(np.uint32)
                rows = encode_fixed(store, series.msgtype, vals, n, series.strings)
                payloads = [memoryview(r) for r in rows]
            items.extend(zip(series.log_ns.tolist(), [conn] * n, payloads, strict=True))
        items.sort(key=lambda x: x[0])
        for ts, conn, data in items:
            writer.write(conn, ts, data)
    if not with_definitions:
        import sqlite3  # noqa: PLC0415

        for db in path.glob('*.db3'):
            with sqlite3.connect(db) as con:
                con.execute('DELETE FROM message_definitions')
    return path


def write_results(
    out_dir: str | Path,
    runs: Sequence[SyntheticRun] | None = None,
    duration_s: float = 1800.0,
    step_s: float = 0.1,
    seed: int = 1,
) -> Path:
    """Write a synthetic results directory (``manifest.json`` and ``bags/<id>/``).

    Parameters
    ----------
    out_dir : str or pathlib.Path
        Results directory (created; its ``bags/<id>`` must not exist).
    runs : Sequence[SyntheticRun] or None
        Configurations, default :func:`default_matrix`.
    duration_s : float
        Run length [s].
    step_s : float
        Step and recording period [s].
    seed : int
        Seed of the drive cycle.

    Returns
    -------
    pathlib.Path
        The results directory.
    """
    out = Path(out_dir)
    runs = list(runs) if runs is not None else default_matrix()
    data = simulate(runs, duration_s, step_s, seed)
    (out / 'bags').mkdir(parents=True, exist_ok=True)
    entries = []
    for run in runs:
        write_bag(out / 'bags' / run.run_id, data[run.run_id])
        entries.append({
            'id': run.run_id,
            'delay_s': {d: run.delay_s for d in DIRECTION_NAMES},
            'compensator': run.compensator,
            'lambda': run.lam if run.compensator == 'sliding' else None,
            'seed': seed,
            'bag': f'bags/{run.run_id}',
            'wall_time_s': 0.0,
            'config': {'cycle': 'synthetic', 'duration_s': duration_s, 'step_s': step_s,
                       'recording_period_s': step_s},
        })
    (out / 'manifest.json').write_text(json.dumps({'runs': entries}, indent=2))
    return out
