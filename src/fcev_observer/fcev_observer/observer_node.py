# SPDX-License-Identifier: Apache-2.0
"""Observer: reconstructs the remote site's coupling signals from delayed samples.

One node per receiving site (``site: site1`` or ``site2``). It feeds every sample that
arrives on the site's ``…/coupling/in`` topic to one compensator per signal
(:mod:`fcev_observer.compensators`, the kernels the offline engine runs) and publishes,
once per step ``k``, the estimate **for** ``t_{k+1}`` on ``…/coupling/estimate``
(stamped ``t_{k+1}``), which the site model consumes at step ``k+1``. In paced mode each
step first takes the samples queued on its subscriptions
(:func:`fcev_common.coupling.take_queued`; docs/design.md, "Step hand-off in paced mode").

Compensator ``model_based`` runs a local copy of the remote site's kernel driven by
this site's own outgoing samples (``…/coupling/out``): at site 1 a copy of site 2
(motors, vehicle) predicts speed and power request from site 1's torque demand and
source power; at site 2 a copy of site 1 (driver, ECU, sources, with the drive cycle)
predicts torque demand and source power. The copy's parameters are read from the
remote site's parameter file (``model.params_file``, ``model.preset``).

Every received sample passes the shared receive checks first
(:class:`fcev_common.coupling.CouplingReceiver`; docs/design.md, "Hostile input on the
coupling topics"). They count the missing sequence numbers (``gaps``), pin the publisher
in paced mode, and keep the newest valid sample (the inactive fallback) and its coupling
status: not a sample stamped too far ahead, NaN or infinite, or outside the signal's
physical range (``range.<signal>.low/high``). Samples from a foreign publisher or at a
``seq`` jump do not reach the compensators; the others do, and the compensators drop and
count what is invalid, out of that range or stamped ahead themselves (``samples``,
``late`` and ``invalid`` of the status keep their meaning), their estimates clamped to
the range.

A sliding-observer gain outside the stable range for ``compensator.delay_s`` stops the
node at start (unless ``compensator.allow_unstable``). Status goes to
``/<site>/observer/status`` (fcev_msgs/ObserverStatus, one message per received signal,
named in ``signal``) and ``/diagnostics``. Topics are relative to the node namespace.

``compensator.lambda`` and ``compensator.type`` may be changed while the node runs
(:class:`fcev_common.parameters.LiveParameters`), from the next step on. A gain is
refused with the reason when it is unstable for the configured delay
(``compensator.delay_s``) or for the delay measured so far; a new type takes over the
samples, the measured delay and the last estimate of the old one
(:meth:`fcev_observer.compensators.Compensator.switched`). ``model_based`` can be chosen
at run time only if the node started with it (its model copy follows the remote site
from step 0). Every other parameter is read-only.

The node is managed (:mod:`fcev_common.managed`; ``autostart`` by default): configure
builds the compensators and the model copy, activate starts stepping. While inactive it
keeps stepping and feeding the compensators but publishes the newest received sample
itself (no prediction), the conservative fallback. Every estimate carries the coupling
status of the newest received sample, so a site that consumes estimates learns of the
other site's e-stop from them.
"""

from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from fcev_common import contract, qos
from fcev_common.contract import (
    COMPENSATOR_KINDS,
    DIAGNOSTICS_TOPIC,
    received_by,
    relative,
    sent_by,
    site_topics,
)
from fcev_common.coupling import (
    PIN_CHECK_PERIOD_S,
    WITHHELD,
    CouplingReceiver,
    SignalRange,
    coupling_ranges,
    take_queued,
)
from fcev_common.diagnostics import observer_counts, observer_status, to_message
from fcev_common.entry import run_node
from fcev_common.lockstep import Stepper, ns_to_time, time_to_ns
from fcev_common.managed import AUTOSTART, ManagedNode
from fcev_common.node_parameters import COUPLING_RELIABILITY, LOCKSTEP, STEP_PERIOD
from fcev_common.parameters import ConfigError, LiveParameters, Param, declare
from fcev_msgs import msg as fcev_msg
from fcev_msgs.msg import ObserverStatus
from fcev_observer.compensators import CompensatorConfig, make_compensator
from fcev_observer.errors import FcevObserverError
from fcev_observer.model_copy import ModelCopy
from fcev_site1.cycle import load_cycle, reference_speed
from fcev_site1.site import load_site1_params
from fcev_site2.params import load_site2_params

__all__ = ['COMPENSATOR_OPTIONS', 'ObserverNode', 'main', 'range_parameters']


def _message_class(type_name: str) -> type:
    return getattr(fcev_msg, type_name.rsplit('/', 1)[-1])


#: site -> (received type, its fields, own outgoing type, its fields), from the contract
SITES = {
    site: (
        _message_class(received_by(site).message_type),
        received_by(site).fields,
        _message_class(sent_by(site).message_type),
        sent_by(site).fields,
    )
    for site in contract.SITES
}

PARAMETERS = (
    AUTOSTART,
    Param(
        'site',
        'site2',
        'Receiving site whose input this observer reconstructs [-].',
        choices=tuple(SITES),
    ),
    STEP_PERIOD,
    LOCKSTEP,
    Param(
        'input_upstream',
        'delay_relay',
        'Lock-step: node that publishes .../coupling/in; '
        'relative to the node namespace unless it starts with / [-].',
    ),
    COUPLING_RELIABILITY,
    Param(
        'start_time_s',
        0.0,
        'Paced mode: time of step 0 on the node clock (on the wall '
        "clock: UNIX time, the same as the site's) [s]; 0 starts when ready.",
        low=0.0,
    ),
    Param(
        'status_period_s', 1.0, 'Period of the status and /diagnostics [s].', low=0.01, high=3600.0
    ),
    Param('compensator.type', 'none', 'Compensator [-].', choices=COMPENSATOR_KINDS, dynamic=True),
    Param(
        'compensator.lambda',
        1.0,
        'Sliding-observer gain lambda [1/s]; a change must be '
        'stable for the configured and the measured delay.',
        dynamic=True,
    ),
    Param('compensator.adaptive', False, 'Delay-adaptive gain lambda = product / t_d [-].'),
    Param(
        'compensator.lambda_delay_product',
        1.0 / math.e,
        'Adaptive mode: lambda*t_d kept [-]; stable below pi/2.',
        low=0.0,
    ),
    Param('compensator.order', 1, 'Extrapolation polynomial order [-].', low=0, high=3),
    Param(
        'compensator.window',
        0,
        'Extrapolation samples fitted [-]; 0 = order + 1.',
        low=0,
        high=10000,
    ),
    Param(
        'compensator.filter_s',
        0.0,
        'Model-based residual low-pass time constant [s].',
        low=0.0,
        high=3600.0,
    ),
    Param(
        'compensator.delay_filter_s',
        1.0,
        'Measured-delay smoothing time constant [s].',
        low=0.0,
        high=3600.0,
    ),
    Param(
        'compensator.history_s',
        5.0,
        'Estimate history kept [s]; must exceed the delay.',
        low=0.0,
        high=3600.0,
    ),
    Param('compensator.allow_unstable', False, 'Accept a gain outside the stable range [-].'),
    Param(
        'compensator.delay_s',
        -1.0,
        'Configured one-way delay for the stability check '
        '[s]; < 0 skips the check (delay only measured).',
    ),
    Param(
        'model.params_file',
        '',
        'Parameter file of the remote site for the model copy [path]; empty uses the preset.',
    ),
    Param('model.preset', 'default', 'Preset of the remote site model copy [-].'),
    *(
        Param(
            f'range.{f}.{end}',
            None,
            f'Observer of {site}: {end} end of the accepted {f} [signal unit]; unset: '
            f"the physical range from {site}'s default parameters (coupling_ranges).",
            kind=float,
        )
        for site in SITES
        for f in received_by(site).fields
        for end in ('low', 'high')
    ),
    Param('model.cycle_start_s', 0.0, 'Site-2 copy of site 1: cycle segment start [s].', low=0.0),
    Param(
        'model.cycle_end_s', 0.0, 'Site-2 copy of site 1: cycle segment end [s]; 0 = end.', low=0.0
    ),
)

#: Compensator options the node takes from a compensator configuration
#: (:class:`fcev_observer.compensators.CompensatorConfig`) as ``compensator.<key>``
#: parameters; ``compensator.delay_s`` is the nominal delay of the run, not an option.
COMPENSATOR_OPTIONS = tuple(
    q.name.removeprefix('compensator.')
    for q in PARAMETERS
    if q.name.startswith('compensator.') and q.name != 'compensator.delay_s'
)


def compensator_config(p: dict) -> CompensatorConfig:
    """Compensator configuration from the flat parameter values."""
    d = {
        key.split('.', 1)[1]: p[key]
        for key in p
        if key.startswith('compensator.') and key != 'compensator.delay_s'
    }
    if not d['window']:
        d.pop('window')
    return CompensatorConfig.from_dict(d, name='compensator')


def range_parameters(site: str, params: object) -> dict[str, float]:
    """The ``range.<signal>.low/high`` parameters of the observer of ``site`` from the
    site's own model parameters ``params`` (:func:`fcev_common.link_health.coupling_ranges`,
    the ranges the site node and the offline engine use)."""
    ranges = coupling_ranges(site, params)
    return {
        f'range.{f}.{end}': float(getattr(ranges[f], end))
        for f in received_by(site).fields
        for end in ('low', 'high')
    }


def signal_ranges(site: str, p: dict) -> tuple[SignalRange, ...]:
    """Accepted range of each signal ``site`` receives: the ``range.<signal>.low/high``
    parameters where set, else the physical range from the site's default parameters
    (:func:`fcev_common.link_health.coupling_ranges`).

    Raises
    ------
    ConfigError
        A range whose high end is not above its low end.
    """
    params = load_site1_params() if site == 'site1' else load_site2_params()
    physical = coupling_ranges(site, params)
    out = []
    for f in received_by(site).fields:
        low, high = (p[f'range.{f}.{end}'] for end in ('low', 'high'))
        r = SignalRange(
            physical[f].low if low is None else low, physical[f].high if high is None else high
        )
        if not r.low < r.high:
            raise ConfigError(
                f'parameter range.{f}.high = {r.high:g}: must be > range.{f}.low = {r.low:g}'
            )
        out.append(r)
    return tuple(out)


def model_copy(site: str, p: dict, dt_s: float) -> ModelCopy:
    """The model copy of the remote site, from the ``model.*`` parameters."""
    path = p['model.params_file'] or None
    if site == 'site1':  # predict site 2 from site 1's torque demand and source power
        return ModelCopy(site, load_site2_params(path, preset=p['model.preset']), dt_s)
    # predict site 1 from the drive cycle and site 2's speed and power request
    params = load_site1_params(path, preset=p['model.preset'])
    v_grid = reference_speed(
        load_cycle(params.drive_cycle),
        dt_s,
        p['model.cycle_start_s'],
        p['model.cycle_end_s'] or None,
        names=('model.cycle_start_s', 'model.cycle_end_s', 'step_period_s'),
    )
    return ModelCopy(site, params, dt_s, v_grid)


class ObserverNode(ManagedNode):
    """One compensator per received signal; publishes the estimate for the next step.

    Attributes
    ----------
    receiver : CouplingReceiver
        The shared receive checks of the received samples (after configure).
    """

    def __init__(self, **node_options: object) -> None:
        super().__init__('observer', **node_options)

    def configure(self) -> None:
        """Read and check the parameters; build the compensators, the model copy, the
        subscriptions and the publishers."""
        p = declare(self, PARAMETERS)
        self._site = p['site']
        in_type, self._fields, own_type, self._own_fields = SITES[self._site]
        self._dt_ns = round(p['step_period_s'] * 1e9)
        delay = p['compensator.delay_s'] if p['compensator.delay_s'] >= 0 else None
        ranges = signal_ranges(self._site, p)
        try:
            config = compensator_config(p)
            self._comps = [
                make_compensator(config.with_range(r), p['step_period_s'], delay) for r in ranges
            ]
            self._model = (
                model_copy(self._site, p, p['step_period_s'])
                if config.type in contract.MODEL_COPY_KINDS
                else None
            )
        except (FcevObserverError, ValueError) as err:
            raise ConfigError(str(err)) from None
        self._config = config
        self._values = p
        self._delay_s = delay
        self._warm_up(config, p['step_period_s'], delay)
        self._est_type = in_type
        # the shared receive checks: gaps, the newest sample and its status, and which
        # samples reach the compensators (they check values and stamps themselves)
        self.receiver = CouplingReceiver(f'observer_{self._site}', self._fields, ranges)
        self._local = (0.0, 0.0)
        profile = qos.coupling_profile(p['coupling_reliability'])
        topics = site_topics(self._site)
        topic_in, topic_own = relative(topics.incoming), relative(topics.out)
        self._stepper = Stepper(
            self,
            step_period_ns=self._dt_ns,
            lockstep=p['lockstep'],
            step=self._on_step,
            start_time_ns=round(p['start_time_s'] * 1e9) or None,
        )
        self._stepper.add_input(topic_in, p['input_upstream'], lag=0)
        # paced: (subscription, callback), whose queue each step takes first
        self._queued = [self._subscribe(in_type, topic_in, profile)]
        if self._model is not None:
            self._stepper.add_input(topic_own, self._site, lag=0)
            self._queued.append(self._subscribe(own_type, topic_own, profile))
        self._queue_depth = profile.depth
        self._topic_in, self._topic_own = topic_in, topic_own
        if not p['lockstep']:  # pin the publisher of the received samples
            self.create_timer(PIN_CHECK_PERIOD_S, self._check_publishers)
        self._pub_est = self._stepper.counted(
            self.create_publisher(in_type, relative(topics.estimate), profile)
        )
        self._pub_status = self.create_publisher(
            ObserverStatus, relative(topics.observer_status), qos.STATE
        )
        self._pub_diag = self.create_publisher(
            DiagnosticArray, relative(DIAGNOSTICS_TOPIC), qos.STATE
        )
        self.live = LiveParameters(
            self, PARAMETERS, p, self._apply_parameters, self._check_parameters
        )
        self.create_timer(p['status_period_s'], self._publish_status)

    def activate(self) -> None:
        """Step from the common start (first activation); later, compensate again."""
        if not self.started:
            self._stepper.ready()

    def _changed_config(self, values: dict) -> CompensatorConfig:
        """The compensator configuration with the dynamic ``values``, checked for the
        configured delay and the delay measured so far.

        Raises
        ------
        ConfigError
            The configuration is invalid, a gain is unstable for either delay (the
            message gives the stable range), or ``model_based`` is asked for without the
            model copy.
        """
        try:
            config = compensator_config({**self._values, **values})
            if config.type in contract.MODEL_COPY_KINDS and self._model is None:
                raise ConfigError(
                    f"parameter compensator.type = '{config.type}': the model "
                    'copy runs only when the observer starts with a model copy '
                    '(it follows the remote site from step 0)'
                )
            measured = [c.delay_s for c in self._comps if math.isfinite(c.delay_s)]
            delays = ([self._delay_s] if self._delay_s is not None else []) + (
                [max(measured)] if measured else []
            )
            for delay in delays:
                config.validate_for_delay(delay)
        except FcevObserverError as err:
            raise ConfigError(str(err)) from None
        return config

    def _check_parameters(self, changes: dict, values: dict) -> None:
        self._changed_config(values)

    def _apply_parameters(self, changes: dict) -> None:
        """Take accepted run-time changes (:class:`fcev_common.parameters.LiveParameters`)."""
        config = self._changed_config({**self.live.values, **changes})
        if config.type != self._config.type:
            self._comps = [c.switched(config) for c in self._comps]
        elif config.lambda_per_s != self._config.lambda_per_s:
            for c in self._comps:
                c.set_gain(config.lambda_per_s)
        self._config = config

    @staticmethod
    def _warm_up(config: CompensatorConfig, dt_s: float, delay_s: float | None) -> None:
        """Load the compiled compensator kernels now, not at the first sample (a few
        hundred ms of real time)."""
        comp = make_compensator(config, dt_s, delay_s)
        comp.receive(0.0, 0, 1)
        comp.estimate(2, 0.0)

    def _on_message(self, topic: str, msg) -> None:
        if self._stepper.lockstep:
            self._stepper.receive(topic, msg)
        elif topic == self._topic_in:
            self._feed(msg, self.get_clock().now().nanoseconds)
        else:
            self._local = tuple(getattr(msg, f) for f in self._own_fields)

    def _feed(self, msg, arrival_ns: int) -> None:
        """Hand a received sample to the compensators unless the shared receive checks
        withhold it (foreign, at a ``seq`` jump: :data:`fcev_common.coupling.WITHHELD`);
        the compensators drop and count the others themselves."""
        if not self.receiver.accept(msg, arrival_ns) and self.receiver.dropped in WITHHELD:
            return
        stamp = time_to_ns(msg.header.stamp)
        for comp, f in zip(self._comps, self._fields):
            comp.receive(getattr(msg, f), stamp, arrival_ns)

    @property
    def gaps(self) -> int:
        """Missing sequence numbers of the received stream [-]."""
        return self.receiver.gaps

    @property
    def compensators(self) -> tuple:
        """The compensators, one per received signal (contract order)."""
        return tuple(self._comps)

    def _check_publishers(self) -> None:
        """Samples from a second publisher on the input topic are foreign
        (:meth:`fcev_common.coupling.CouplingReceiver.check_publishers`)."""
        infos = self.get_publishers_info_by_topic(self.resolve_topic_name(self._topic_in))
        self.receiver.check_publishers([bytes(i.endpoint_gid) for i in infos])

    def _subscribe(self, msg_type: type, topic: str, profile) -> tuple:
        def callback(msg) -> None:
            self._on_message(topic, msg)

        return self.create_subscription(msg_type, topic, callback, profile), callback

    def _on_step(self, k: int, t_ns: int, released: dict[str, list]) -> None:
        if self._stepper.lockstep:
            for msg in released[self._topic_in]:
                self._feed(msg, t_ns)
            own = released.get(self._topic_own, [])
            if own:
                self._local = tuple(getattr(own[-1], f) for f in self._own_fields)
        else:  # what has arrived, not one message per executor wake-up (take_queued)
            for sub, callback in self._queued:
                take_queued(sub, callback, self._queue_depth)
        model = (math.nan, math.nan)
        if self._model is not None:
            model = self._model.advance(k, *self._local)
        target = t_ns + self._dt_ns
        est = self._est_type(seq=k + 1, status=self.receiver.sender_status)
        for comp, f, m, newest in zip(self._comps, self._fields, model, self.receiver.values):
            value = comp.estimate(target, m)  # inactive too: the compensator keeps its state
            setattr(est, f, value if self.active else newest)
        est.header.stamp = ns_to_time(target)
        self._pub_est(est)

    def _publish_status(self) -> None:
        now = self.get_clock().now().to_msg()
        diag = DiagnosticArray()
        diag.header.stamp = now
        for comp, f in zip(self._comps, self._fields):
            s = comp.status()
            msg = ObserverStatus(
                signal=f,
                compensator=s['compensator'],
                gain=s['gain'],
                delay=s['delay'] if math.isfinite(s['delay']) else 0.0,
                gain_delay_product=(
                    s['gain_delay_product'] if math.isfinite(s['gain_delay_product']) else 0.0
                ),
                stable=bool(s['stable']),
                samples=s['samples'],
                gaps=self.gaps,
                late=s['late'],
                invalid=s['invalid'],
            )
            msg.header.stamp = now
            self._pub_status.publish(msg)
        # one /diagnostics status for the site's compensators (fcev_common.diagnostics)
        rx = self.receiver
        counts = observer_counts(
            [comp.status() for comp in self._comps],
            self._fields,
            rx.gaps,
            rx.seq_jumps + rx.foreign,
        )
        diag.status.append(
            to_message(observer_status(self._site, counts), DiagnosticStatus, KeyValue)
        )
        self._pub_diag.publish(diag)


def main(argv=None) -> int:
    return run_node('observer', __doc__, PARAMETERS, ObserverNode, argv)


if __name__ == '__main__':
    raise SystemExit(main())
