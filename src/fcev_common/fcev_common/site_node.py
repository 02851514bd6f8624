# SPDX-License-Identifier: Apache-2.0
"""What the two site nodes share around their kernels: input, output, safety, live changes.

A site node (``fcev_site1.site1_node``, ``fcev_site2.site2_node``) is a :class:`SiteNode`,
a managed node (:mod:`fcev_common.managed`) with:

* at construction, the site's e-stop input (:class:`fcev_common.site_safety.SiteSafety`);
* at configure, after the node built its model, :meth:`SiteNode.wire`: the stepper
  (:class:`fcev_common.lockstep.Stepper`), the coupling input and link monitor
  (:class:`fcev_common.coupling.SiteInput`), the coupling output, ``/diagnostics`` and
  its timer, and the run-time parameter changes
  (:class:`fcev_common.parameters.LiveParameters`): a new link timeout or resume time is
  checked by the link monitor (:meth:`~fcev_common.coupling.SiteInput.check_link_timing`)
  and applied to it; the site takes the changes of its own safe-state parameter in
  :meth:`SiteNode.apply_changes`;
* at the first activation, stepping from the common start;
* at every step: the input values and the link state, the safe state judged
  (:meth:`~fcev_common.site_safety.SiteSafety.update`), the site's
  :meth:`SiteNode.step_model` (kernel step and samples), then, once the samples are out,
  the log lines and, on a change of the link or the safe state, ``/diagnostics``.

The state messages are filled from the kernel's output row by
:mod:`fcev_common.site_outputs` (:meth:`SiteNode.state_publisher`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray

from fcev_common import qos
from fcev_common.contract import DIAGNOSTICS_TOPIC, STATES, received_by, relative, sent_by
from fcev_common.coupling import SiteInput, coupling_ranges
from fcev_common.lockstep import Stepper
from fcev_common.managed import ManagedNode
from fcev_common.parameters import ConfigError, LiveParameters, Param
from fcev_common.site_outputs import STATE_FIELDS, columns, filled
from fcev_common.site_safety import SiteSafety

__all__ = ['LINK_TIMING', 'SiteNode', 'link_timing_change', 'on_grid', 'state_period_ns']

#: The link-health parameters that may change while a site node runs.
LINK_TIMING = ('link.timeout_s', 'link.resume_s')


def state_period_ns(p: Mapping[str, Any]) -> int:
    """``state_period_s`` of the declared parameters ``p`` [ns] (0: every step).

    Raises
    ------
    ConfigError
        It is not a multiple of ``step_period_s``.
    """
    period, step = round(p['state_period_s'] * 1e9), round(p['step_period_s'] * 1e9)
    if period % step:
        raise ConfigError(
            f'parameter state_period_s = {p["state_period_s"]:g}: must be 0 or a multiple '
            f'of step_period_s = {p["step_period_s"]:g}'
        )
    return period


def on_grid(stamp: Any, period_ns: int) -> bool:
    """Whether ``stamp`` (``builtin_interfaces/Time``) is a multiple of ``period_ns``
    (0: every stamp is)."""
    return not period_ns or (stamp.sec * 1_000_000_000 + stamp.nanosec) % period_ns == 0


def link_timing_change(
    changes: Mapping[str, Any], values: Mapping[str, Any]
) -> tuple[float, float] | None:
    """(timeout, resume time) [s] in force after ``changes``, where they touch either;
    else None. ``values`` are every dynamic value after the change."""
    if set(LINK_TIMING) & set(changes):
        return values['link.timeout_s'], values['link.resume_s']
    return None


class SiteNode(ManagedNode):
    """A site node: its kernel stepped with the shared wiring (see the module documentation).

    Subclasses implement :meth:`configure` (declare, build the model, then :meth:`wire`)
    and :meth:`step_model`, and may override :meth:`apply_changes` and
    :attr:`in_safe_state`.

    Parameters
    ----------
    site : str
        ``site1`` or ``site2`` (also the node name).
    safe_action : str
        What the site's safe state does, for the log (``brake to a stop``).

    Attributes
    ----------
    safety : SiteSafety
        E-stop input and safe-state supervisor.
    stepper : Stepper
        Steps the node (after :meth:`wire`).
    coupling_input : SiteInput
        Coupling input and link monitor (after :meth:`wire`).
    live : LiveParameters
        Run-time parameter changes (after :meth:`wire`).
    """

    def __init__(self, site: str, safe_action: str, **node_options: Any) -> None:
        super().__init__(site, **node_options)
        self.site = site
        self.safety = SiteSafety(self, site, safe_action)

    # -- what a site implements -----------------------------------------------------
    def step_model(self, k: int, t_ns: int, values: list, safety_changed: bool) -> None:
        """Step the kernel at step ``k`` (time ``t_ns``) on the input ``values`` and publish
        the step's samples; ``safety_changed``: the safe state was entered or left."""
        raise NotImplementedError

    def apply_changes(self, changes: dict) -> None:
        """Take accepted run-time changes of the site's own parameters (all of them are
        passed; the link timing is applied already)."""

    @property
    def in_safe_state(self) -> bool:
        """The site is in its safe state (the ``safe_state`` value of ``/diagnostics``)."""
        return self.safety.supervisor.safe

    def step_rigs(self, t_ns: int, released: dict[str, list]) -> bool:
        """Take the rigs' measurements released to the step; False while a rig is down,
        which puts the site in its safe state as a silent link does (docs/design.md,
        "Rig seam"). No rigs: True."""
        return True

    def rig_statuses(self) -> list:
        """The rigs' ``DiagnosticStatus`` messages (none without rigs)."""
        return []

    # -- wiring ---------------------------------------------------------------------
    def wire(
        self,
        p: dict,
        parameters: Sequence[Param],
        received: type,
        sent: type,
        outputs: Sequence[str],
    ) -> None:
        """Build the stepper, coupling input and output, diagnostics and live parameters.

        The coupling input accepts each received signal in its physical range from the
        site's own model parameters, ``self.params`` (set by :meth:`configure` before;
        :func:`fcev_common.coupling.coupling_ranges`).

        Parameters
        ----------
        p : dict
            The declared node parameters (:func:`fcev_common.parameters.declare`).
        parameters : sequence of Param
            Every parameter of the node (the dynamic ones may change while it runs).
        received, sent : type
            Message classes of the coupling sample received and sent.
        outputs : sequence of str
            The kernel's output column names (the sent sample carries its fields' columns).
        """
        profile = qos.coupling_profile(p['coupling_reliability'])
        self.stepper = Stepper(
            self,
            step_period_ns=round(p['step_period_s'] * 1e9),
            lockstep=p['lockstep'],
            step=self._on_step,
            start_time_ns=round(p['start_time_s'] * 1e9) or None,
        )
        fields = received_by(self.site).fields
        ranges = coupling_ranges(self.site, self.params)
        self.coupling_input = SiteInput(
            self,
            self.stepper,
            self.site,
            received,
            fields,
            p,
            profile,
            p['input_upstream'],
            tuple(ranges[f] for f in fields),
        )
        direction = sent_by(self.site)
        self._state_period_ns = state_period_ns(p)
        self._sent = (sent, columns(direction.fields, outputs))
        self._publish_sent = self.stepper.counted(
            self.create_publisher(sent, relative(direction.topic_out), profile)
        )
        self._outputs = tuple(outputs)
        self._pub_diag = self.create_publisher(
            DiagnosticArray, relative(DIAGNOSTICS_TOPIC), qos.STATE
        )
        self.live = LiveParameters(self, parameters, p, self._apply, self._check)
        self.create_timer(p['diagnostics_period_s'], self.publish_diagnostics)
        self.safety.link_up = lambda: self.coupling_input.link_up
        self.safety.stepping = lambda: self.started

    def state_publisher(self, msg_type: type, name: str) -> Callable[[Any], None]:
        """Counted publisher of state topic ``STATES.<name>`` (``publish(msg)``); with
        ``state_period_s`` it publishes the messages stamped on that grid only."""
        publish = self._counted_state(msg_type, name)
        if not self._state_period_ns:
            return publish
        keep = self._on_state_grid

        def publish_on_grid(msg: Any) -> None:
            if keep(msg.header.stamp):
                publish(msg)

        return publish_on_grid

    def state_filler(self, msg_type: type, name: str) -> Callable[[np.ndarray, Any], None]:
        """``publish(y, stamp)``: state topic ``STATES.<name>`` filled from output row ``y``
        (:data:`fcev_common.site_outputs.STATE_FIELDS`); off the ``state_period_s`` grid
        nothing is filled or published."""
        publish = self._counted_state(msg_type, name)
        pairs = columns(STATE_FIELDS[name], self._outputs)
        keep = self._on_state_grid

        def fill(y: np.ndarray, stamp: Any) -> None:
            if keep(stamp):
                publish(filled(msg_type, pairs, y, stamp))

        return fill

    def _counted_state(self, msg_type: type, name: str) -> Callable[[Any], None]:
        return self.stepper.counted(
            self.create_publisher(msg_type, relative(getattr(STATES, name)), qos.STATE)
        )

    def _on_state_grid(self, stamp: Any) -> bool:
        """Whether a state message stamped ``stamp`` is published (``state_period_s``)."""
        return on_grid(stamp, self._state_period_ns)

    def publish_sample(self, k: int, stamp: Any, y: np.ndarray) -> None:
        """The coupling sample of step ``k`` from output row ``y``, with the site's status."""
        msg_type, pairs = self._sent
        self._publish_sent(filled(msg_type, pairs, y, stamp, seq=k, status=self.safety.status))

    # -- transitions and steps ------------------------------------------------------
    def activate(self) -> None:
        """Step from the common start (first activation); later, leave the safe state."""
        if not self.started:
            self.stepper.ready()

    def _check(self, changes: dict, values: dict) -> None:
        """Refuse link timing the link monitor cannot take (the reason in the error)."""
        timing = link_timing_change(changes, values)
        if timing is not None:
            self.coupling_input.check_link_timing(*timing)

    def _apply(self, changes: dict) -> None:
        """Take accepted run-time changes (:class:`fcev_common.parameters.LiveParameters`)."""
        timing = link_timing_change(changes, {**self.live.values, **changes})
        if timing is not None:
            self.coupling_input.set_link_timing(*timing)
        self.apply_changes(changes)

    def _on_step(self, k: int, t_ns: int, released: dict[str, list]) -> None:
        inp = self.coupling_input
        if k == 0:
            inp.start(t_ns)
        values, link_changed = inp.step(t_ns, released)
        link_up = self.step_rigs(t_ns, released) and inp.link_up
        safety_changed = self.safety.update(t_ns, link_up, inp.remote_status, self.active)
        self.step_model(k, t_ns, values, safety_changed)
        # a log line costs milliseconds (rclpy finds its caller): after the samples are out
        if link_changed:
            if inp.link_up:
                self.get_logger().info('link up again')
            else:
                self.get_logger().error('link down')
        self.safety.log_change()
        if link_changed or safety_changed:
            self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        """``/diagnostics``: the coupling input, the link and the e-stop."""
        diag = DiagnosticArray()
        diag.header.stamp = self.get_clock().now().to_msg()
        st = self.stepper
        extra = [
            ('safe_state', self.in_safe_state),
            ('overruns', st.overruns),
            ('max_lateness_s', f'{st.max_lateness_ns * 1e-9:.6f}'),
        ]
        handoff = self.coupling_input.handoff
        if handoff is not None:  # paced on the estimate: docs/design.md, "Step hand-off"
            extra += [
                ('estimates_late', handoff.late),
                ('estimate_max_lag_s', f'{handoff.max_lag_ns * 1e-9:.6f}'),
                ('estimates_refused', handoff.stale + handoff.duplicate + handoff.full),
            ]
        diag.status.extend(self.coupling_input.statuses(extra))
        diag.status.append(self.safety.diagnostic())
        diag.status.extend(self.rig_statuses())
        self._pub_diag.publish(diag)
