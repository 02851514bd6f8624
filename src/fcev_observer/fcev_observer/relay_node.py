# SPDX-License-Identifier: Apache-2.0
"""Delay relay: the emulated Internet between site 1 and site 2 on one host.

For each direction the relay subscribes to the sender's outgoing coupling topic and
republishes every sample on the receiver's incoming topic after the delay that the
direction's link model draws (constant, jitter, trace replay; loss; order kept unless
reordering is on). The message is forwarded unchanged, so its ``header.stamp`` stays
the sender's sample time and ``arrival - stamp`` is the delay the receiver sees.

In lock-step runs deliveries happen at step boundaries: a sample is published in the
first step whose time is at or after its arrival time. In paced runs on simulated time
the relay does not step: one timer per direction on the node clock is armed for the
earliest pending arrival time and re-armed after each delivery. On the wall clock a
delivery thread sleeps to the earliest arrival time and publishes there, outside the
executor, so neither the executor's wake-up latency nor the callbacks it is running
(samples in, statistics) delay a delivery.

Every received sample passes the shared receive checks
(:class:`fcev_common.coupling.CouplingReceiver`, without ranges; docs/design.md, "Hostile
input on the coupling topics"), which count the missing sequence numbers (``gaps``)
whatever a forged ``seq`` says. Samples they drop other than as late, with a NaN or
infinite field, stamped too far ahead of their arrival at the relay, out of
:data:`fcev_common.link_health.ANY_VALUE` or at a ``seq`` jump, are not relayed and are
counted as ``invalid``; a late one (a duplicate) is relayed as before. Statistics per
direction
go to ``/link/statistics`` (fcev_msgs/LinkStatistics) and ``/diagnostics`` every
``statistics_period_s``.

The node is managed (:mod:`fcev_common.managed`; ``autostart`` by default). While it is
inactive the emulated link is cut: pending and new samples are dropped and counted
(``blocked`` on ``/diagnostics``), so both sites' link monitors find the link down.
"""

from __future__ import annotations

import heapq
import math
import sys
import threading
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from fcev_common import contract, qos
from fcev_common.coupling import CouplingReceiver
from fcev_common.diagnostics import LinkCounts, link_status, to_message
from fcev_common.entry import run_node
from fcev_common.lockstep import Stepper, announce_ready, time_to_ns
from fcev_common.managed import AUTOSTART, ManagedNode
from fcev_common.parameters import ConfigError, Param, declare
from fcev_msgs import msg as fcev_msg
from fcev_msgs.msg import LinkStatistics
from fcev_observer.errors import FcevObserverError
from fcev_observer.link import Channel, LinkConfig

__all__ = ['DIRECTIONS', 'DelayRelayNode', 'main']

#: Interpreter switch interval on the wall clock (default 5 ms) [s].
_SWITCH_INTERVAL_S = 0.0002
#: Wall clock: gain of the running mean of the publish duration, and its cap [-], [ns].
_COST_GAIN = 0.05
_MAX_LEAD_NS = 2_000_000

#: direction -> (message type, input topic, output topic, sending node, field names), from
#: the contract (:data:`fcev_common.contract.DIRECTIONS`); topics and the node relative to
#: the node namespace
DIRECTIONS = {
    d.name: (
        getattr(fcev_msg, d.message_type.rsplit('/', 1)[-1]),
        contract.relative(d.topic_out),
        contract.relative(d.topic_in),
        d.sender,
        d.fields,
    )
    for d in contract.DIRECTIONS
}


def _link_params(d: str) -> tuple[Param, ...]:
    """Parameters of the link model of direction ``d`` (see fcev_observer.link)."""
    return (
        Param(f'{d}.enabled', True, f'Relay direction {d} [-].'),
        Param(
            f'{d}.model', 'constant', 'Delay model [-].', choices=('constant', 'jitter', 'trace')
        ),
        Param(f'{d}.delay_s', 0.0, 'One-way base delay [s].', low=0.0, high=3600.0),
        Param(
            f'{d}.jitter.distribution',
            'normal',
            'Jitter distribution [-].',
            choices=('uniform', 'normal', 'shifted_gamma'),
        ),
        Param(f'{d}.jitter.std_s', None, 'Jitter standard deviation [s].', low=0.0, kind=float),
        Param(f'{d}.jitter.mean_s', None, 'Normal jitter mean [s].', kind=float),
        Param(f'{d}.jitter.low_s', None, 'Uniform jitter lower bound [s].', kind=float),
        Param(f'{d}.jitter.high_s', None, 'Uniform jitter upper bound [s].', kind=float),
        Param(f'{d}.jitter.shape', None, 'Shifted-gamma shape [-].', low=0.0, kind=float),
        Param(f'{d}.jitter.scale_s', None, 'Shifted-gamma scale [s].', low=0.0, kind=float),
        Param(f'{d}.trace.file', '', 'Trace file of one-way delays, RTTs or ping output [path].'),
        Param(
            f'{d}.trace.format', 'one_way', 'Trace format [-].', choices=('one_way', 'rtt', 'ping')
        ),
        Param(f'{d}.trace.unit', 's', 'Unit of one_way/rtt traces [-].', choices=('s', 'ms', 'us')),
        Param(f'{d}.trace.loop', True, 'Restart the trace when exhausted [-].'),
        Param(
            f'{d}.loss.model',
            'none',
            'Loss model [-].',
            choices=('none', 'bernoulli', 'gilbert_elliott'),
        ),
        Param(
            f'{d}.loss.rate', None, 'Bernoulli loss probability [-].', low=0.0, high=1.0, kind=float
        ),
        Param(
            f'{d}.loss.p_good_to_bad',
            None,
            'Gilbert-Elliott good->bad probability [-].',
            low=0.0,
            high=1.0,
            kind=float,
        ),
        Param(
            f'{d}.loss.p_bad_to_good',
            None,
            'Gilbert-Elliott bad->good probability [-].',
            low=0.0,
            high=1.0,
            kind=float,
        ),
        Param(
            f'{d}.loss.loss_in_good',
            None,
            'Loss probability in the good state [-].',
            low=0.0,
            high=1.0,
            kind=float,
        ),
        Param(
            f'{d}.loss.loss_in_bad',
            None,
            'Loss probability in the bad state [-].',
            low=0.0,
            high=1.0,
            kind=float,
        ),
        Param(f'{d}.reorder', False, 'Let late samples be overtaken [-].'),
        Param(f'{d}.seed', 1, 'Seed of the link random streams [-].', low=0, high=2**31 - 1),
    )


PARAMETERS = (
    AUTOSTART,
    Param('lockstep', False, 'Step with the lock-step clock (deliver at step boundaries) [-].'),
    Param('step_period_s', 0.01, 'Step period of the simulation [s].', low=1e-4, high=1.0),
    Param(
        'coupling_reliability',
        'reliable',
        'QoS reliability of the coupling topics [-].',
        choices=('reliable', 'best_effort'),
    ),
    Param(
        'statistics_period_s',
        1.0,
        'Period of /link/statistics and /diagnostics [s].',
        low=0.01,
        high=3600.0,
    ),
    Param(
        'delay_window',
        100000,
        'Number of recent delays kept for the percentiles [-].',
        low=10,
        high=10_000_000,
    ),
) + tuple(p for d in contract.DIRECTION_NAMES for p in _link_params(d))


def link_config_from_parameters(values: dict, direction: str) -> LinkConfig:
    """Nested link configuration of ``direction`` from the flat parameter values."""
    tree: dict = {}
    prefix = f'{direction}.'
    for name, value in values.items():
        if not name.startswith(prefix) or value is None or name.endswith('.enabled'):
            continue
        keys = name[len(prefix) :].split('.')
        node = tree
        for key in keys[:-1]:
            node = node.setdefault(key, {})
        node[keys[-1]] = value
    model = tree.get('model', 'constant')
    if model != 'jitter':
        tree.pop('jitter', None)
    if model != 'trace':
        tree.pop('trace', None)
    loss = tree.get('loss', {})
    if loss.get('model', 'none') == 'none':
        tree['loss'] = {'model': 'none'}
    try:
        return LinkConfig.from_dict(tree, name=direction)
    except FcevObserverError as err:
        raise ConfigError(str(err)) from None


#: Counters of each direction since the start, as in fcev_msgs/LinkStatistics and
#: fcev_common.diagnostics.LinkCounts (which adds ``blocked``).
COUNTERS = ('received', 'delivered', 'lost', 'invalid', 'gaps', 'late')


@dataclass
class _Direction:
    name: str
    channel: Channel
    fields: tuple[str, ...]
    publish: object = None
    pending: list = field(default_factory=list)
    order: int = 0
    counts: dict = field(default_factory=lambda: dict.fromkeys(COUNTERS, 0))
    receiver: CouplingReceiver | None = None
    last_delivered_stamp: int = -1
    delays_ns: deque = field(default_factory=deque)
    reported: LinkCounts | None = None  # counts of the previous /diagnostics
    blocked: int = 0
    timer: object = None
    armed_ns: int | None = None


class DelayRelayNode(ManagedNode):
    """Relays coupling samples between the sites with emulated Internet delay (managed)."""

    def __init__(self, **node_options: object) -> None:
        super().__init__('delay_relay', **node_options)
        self._thread: threading.Thread | None = None

    def configure(self) -> None:
        """Read and check the parameters; build the link models, the subscriptions, the
        publishers and (on the wall clock) the delivery thread."""
        p = declare(self, PARAMETERS)
        self._dt_ns = round(p['step_period_s'] * 1e9)
        profile = qos.coupling_profile(p['coupling_reliability'])
        self._window = p['delay_window']
        self._dirs: dict[str, _Direction] = {}
        self._lockstep = p['lockstep']
        # Sleeping to the arrival time is only right when the node clock is the wall clock.
        sim_time = self.get_parameter('use_sim_time').value
        self._lock = threading.Condition()
        self._thread: threading.Thread | None = None
        self._stopping = False
        # Paced and wall-clock runs need no steps: each direction delivers on its timer.
        self._stepper = (
            Stepper(self, step_period_ns=self._dt_ns, lockstep=True, step=self._on_step)
            if self._lockstep
            else None
        )
        for name, (msg_type, topic_in, topic_out, sender, fields) in DIRECTIONS.items():
            if not p[f'{name}.enabled']:
                continue
            config = link_config_from_parameters(p, name)
            try:
                channel = Channel(config)
            except FcevObserverError as err:
                raise ConfigError(str(err)) from None
            d = _Direction(
                name,
                channel,
                fields,
                delays_ns=deque(maxlen=self._window),
                receiver=CouplingReceiver(f'fcev/link/{name}', fields),
            )
            pub = self.create_publisher(msg_type, topic_out, profile)
            if self._lockstep:
                d.publish = self._stepper.counted(pub)
                self._stepper.add_input(topic_in, sender, lag=0)
            elif sim_time:
                d.publish = pub.publish
                d.timer = self.create_timer(1.0, lambda d=d: self._on_due(d))
                d.timer.cancel()
            else:
                d.publish = pub.publish
            self._dirs[topic_in] = d
            self.create_subscription(
                msg_type, topic_in, lambda msg, t=topic_in: self._on_sample(t, msg), profile
            )
        if not self._dirs:
            raise ConfigError(
                'parameters site1_to_site2.enabled and site2_to_site1.enabled '
                'are both false: nothing to relay'
            )
        self._stats_pub = self.create_publisher(
            LinkStatistics, contract.relative(contract.LINK_STATISTICS_TOPIC), qos.STATE
        )
        self._diag_pub = self.create_publisher(
            DiagnosticArray, contract.relative(contract.DIAGNOSTICS_TOPIC), qos.STATE
        )
        self.create_timer(p['statistics_period_s'], self._publish_statistics)
        if not (self._lockstep or sim_time):
            # The delivery thread must get the interpreter within a fraction of a
            # millisecond of waking, not after the default 5 ms switch interval.
            sys.setswitchinterval(_SWITCH_INTERVAL_S)
            self._thread = threading.Thread(
                target=self._deliver_on_time, name='delivery', daemon=True
            )
            self._thread.start()

    def activate(self) -> None:
        """Report ready for step 0 (first activation); from now on samples are relayed."""
        if self.started:
            return
        if self._stepper is not None:
            self._stepper.ready()
        else:
            announce_ready(self)

    def deactivate(self) -> None:
        """Cut the emulated link: pending samples are dropped, new ones not relayed."""
        with self._lock:
            for d in self._dirs.values():
                d.blocked += len(d.pending)
                d.pending.clear()
                if d.timer is not None:
                    d.timer.cancel()
                    d.armed_ns = None

    def release(self) -> None:
        """Stop the delivery thread (samples still pending are not delivered)."""
        if self._thread is not None:
            with self._lock:
                self._stopping = True
                self._lock.notify()
            self._thread.join(timeout=2.0)
            self._thread = None

    def counts(self) -> dict[str, dict[str, int]]:
        """The counters of each relayed direction (:data:`COUNTERS`) by direction name."""
        with self._lock:
            return {d.name: dict(d.counts) for d in self._dirs.values()}

    # -- samples in ----------------------------------------------------------
    def _on_sample(self, topic: str, msg) -> None:
        if self._lockstep:
            self._stepper.receive(topic, msg)
        elif self._thread is not None:
            with self._lock:
                head = self._next_due()
                arrival = self._accept(self._dirs[topic], msg, self.get_clock().now().nanoseconds)
                if arrival is not None and (head is None or arrival < head):
                    self._lock.notify()  # the delivery thread sleeps for a later arrival
        else:
            d = self._dirs[topic]
            now_ns = self.get_clock().now().nanoseconds
            arrival = self._accept(d, msg, now_ns)
            if arrival is not None:
                self._arm_timer(d, arrival)
            # A sender steps periodically, so its new sample often comes in just when an
            # older one falls due: deliver now rather than one executor pass later.
            for other in self._dirs.values():
                if other.pending and other.pending[0][0] <= now_ns:
                    self._deliver_due(other, now_ns)
                    self._rearm(other)

    def _accept(self, d: _Direction, msg, now_ns: int) -> int | None:
        """Count, check and schedule a sample received at ``now_ns``; return its arrival
        time [ns] at the receiver or None."""
        counts = d.counts
        counts['received'] += 1
        # An invalid sample was received: it is counted as invalid, not as a gap.
        rx = d.receiver
        taken = rx.accept(msg, now_ns)
        counts['gaps'] = rx.gaps
        if not self.active:
            d.blocked += 1
            return None
        if not taken and rx.dropped != 'late':
            counts['invalid'] += 1
            return None
        arrival = d.channel.send(time_to_ns(msg.header.stamp))
        if arrival is None:
            counts['lost'] += 1
            return None
        heapq.heappush(d.pending, (arrival, d.order, msg))
        d.order += 1
        return arrival

    # -- samples out ---------------------------------------------------------
    def _deliver_due(self, d: _Direction, now_ns: int) -> None:
        for msg in self._pop_due(d, now_ns):
            d.publish(msg)

    def _pop_due(self, d: _Direction, now_ns: int, record: bool = True) -> list:
        """Take the samples due by ``now_ns`` off the queue and count them."""
        out = []
        while d.pending and d.pending[0][0] <= now_ns:
            _, _, msg = heapq.heappop(d.pending)
            stamp = time_to_ns(msg.header.stamp)
            if stamp < d.last_delivered_stamp:
                d.counts['late'] += 1
            d.last_delivered_stamp = max(d.last_delivered_stamp, stamp)
            if record:
                d.delays_ns.append(now_ns - stamp)
            d.counts['delivered'] += 1
            out.append(msg)
        return out

    def _next_due(self) -> int | None:
        return min((d.pending[0][0] for d in self._dirs.values() if d.pending), default=None)

    def _deliver_on_time(self) -> None:
        """Delivery thread (wall clock): sleep to the next arrival time, publish.

        A publish takes a few hundred microseconds (serialisation, the reliable
        writer); the thread starts it early by its recent duration (a running mean),
        so that the sample leaves the relay at its arrival time. The delay statistics
        are taken when the publish returns.
        """
        clock = self.get_clock()
        cost_ns = 0.0
        while True:
            with self._lock:
                if self._stopping:
                    return
                due = self._next_due()
                now_ns = clock.now().nanoseconds
                lead_ns = min(int(cost_ns), _MAX_LEAD_NS)
                if due is None or due - lead_ns > now_ns:
                    self._lock.wait(None if due is None else (due - lead_ns - now_ns) * 1e-9)
                    continue
                batch = [
                    (d, self._pop_due(d, now_ns + lead_ns, record=False))
                    for d in self._dirs.values()
                ]
            for d, msgs in batch:  # publish outside the lock: samples keep coming in
                for msg in msgs:
                    before = clock.now().nanoseconds
                    d.publish(msg)
                    after = clock.now().nanoseconds
                    cost_ns += _COST_GAIN * ((after - before) - cost_ns)
                    with self._lock:
                        d.delays_ns.append(after - time_to_ns(msg.header.stamp))

    def _on_step(self, k: int, t_ns: int, released: dict[str, list]) -> None:
        for topic, msgs in released.items():
            d = self._dirs[topic]
            for msg in msgs:
                self._accept(d, msg, t_ns)
        for d in self._dirs.values():
            self._deliver_due(d, t_ns)

    def _arm_timer(self, d: _Direction, due_ns: int) -> None:
        """Make the direction's timer fire at ``due_ns`` if that is before its armed time."""
        if d.armed_ns is None or due_ns < d.armed_ns:
            self._rearm(d)

    def _rearm(self, d: _Direction) -> None:
        """Arm the direction's timer for the earliest pending arrival (cancel if none)."""
        if not d.pending:
            d.timer.cancel()
            d.armed_ns = None
            return
        d.armed_ns = d.pending[0][0]
        now_ns = self.get_clock().now().nanoseconds
        d.timer.timer_period_ns = max(d.armed_ns - now_ns, 1000)
        d.timer.reset()

    def _on_due(self, d: _Direction) -> None:
        self._deliver_due(d, self.get_clock().now().nanoseconds)
        self._rearm(d)

    # -- statistics ----------------------------------------------------------
    def _publish_statistics(self) -> None:
        now = self.get_clock().now()
        diag = DiagnosticArray()
        diag.header.stamp = now.to_msg()
        for d in self._dirs.values():
            with self._lock:
                delays = np.asarray(d.delays_ns, dtype=np.int64) * 1e-9
            stats = LinkStatistics(direction=d.name, **d.counts)
            stats.header.stamp = now.to_msg()
            if delays.size:
                stats.delay_last = float(delays[-1])
                stats.delay_mean = float(delays.mean())
                stats.delay_min = float(delays.min())
                stats.delay_max = float(delays.max())
                stats.delay_p99 = float(np.percentile(delays, 99))
            self._stats_pub.publish(stats)
            nan = math.nan
            counts = LinkCounts(
                **d.counts,
                delay_last_s=stats.delay_last if delays.size else nan,
                delay_mean_s=stats.delay_mean if delays.size else nan,
                delay_p99_s=stats.delay_p99 if delays.size else nan,
                blocked=d.blocked,
            )
            status = link_status(d.name, counts, d.reported, active=self.active)
            d.reported = counts
            diag.status.append(to_message(status, DiagnosticStatus, KeyValue))
        self._diag_pub.publish(diag)


def main(argv=None) -> int:
    return run_node('delay_relay', __doc__, PARAMETERS, DelayRelayNode, argv)


if __name__ == '__main__':
    raise SystemExit(main())
