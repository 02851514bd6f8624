# SPDX-License-Identifier: Apache-2.0
"""The e-stop input of a site node and the diagnostics of its safe state.

:class:`SiteSafety` gives a site node its latched e-stop (:mod:`fcev_common.estop`):

* topic :data:`~fcev_common.contract.ESTOP_TOPIC` (``std_msgs/msg/Bool``): ``true``
  latches, ``false`` is ignored;
* service :data:`~fcev_common.contract.ESTOP_ENGAGE` (``std_srvs/srv/Trigger``): latches;
* service :data:`~fcev_common.contract.ESTOP_RESET` (``std_srvs/srv/Trigger``): releases,
  refused while the link to the other site is down.

They are created with the node and outlive a lifecycle cleanup, so a latched e-stop stays
latched through a reconfiguration. The node judges each step with
:meth:`SiteSafety.update` and reports :meth:`SiteSafety.diagnostic` on ``/diagnostics``
(``<site>: e-stop``: ERROR while either site's e-stop holds this one).

A log line costs rclpy milliseconds (tens for the first of a process: it finds the
caller's source with ``inspect``), which would delay the step that carries the e-stop to
the other site. While the node steps, the lines are therefore written by
:meth:`SiteSafety.log_change`, which the node calls once its step's samples are out.
"""

from __future__ import annotations

from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from fcev_common import qos
from fcev_common.contract import ESTOP_ENGAGE, ESTOP_RESET, ESTOP_TOPIC
from fcev_common.estop import EStopLatch, SafetySupervisor, status_name

__all__ = ['SiteSafety']


class SiteSafety:
    """E-stop input and safe-state supervisor of a site node.

    Parameters
    ----------
    node : rclpy.node.Node
        The site node.
    site : str
        ``site1`` or ``site2`` (the diagnostic status is ``<site>: e-stop``).
    action : str
        What the site's safe state does, for the log (``brake to a stop``).

    Attributes
    ----------
    latch : EStopLatch
        The site's e-stop.
    supervisor : SafetySupervisor
        Safe state and coupling status, judged at every step.
    link_up : callable
        ``link_up() -> bool``, set by the node once its coupling input exists; before,
        nothing steps and a reset is always accepted.
    stepping : callable
        ``stepping() -> bool``: the node steps (a reset needs the link only then).
    """

    def __init__(self, node: Any, site: str, action: str) -> None:
        self._node = node
        self._action = action
        self.name = f'{site}: e-stop'
        self.latch = EStopLatch()
        self.supervisor = SafetySupervisor(self.latch)
        self.link_up: Callable[[], bool] = lambda: True
        self.stepping: Callable[[], bool] = lambda: False
        self._reasons_changed = False
        self._lines: list[tuple[str, str]] = []
        node.create_subscription(Bool, ESTOP_TOPIC, self._on_topic, qos.STATE)
        node.create_service(Trigger, ESTOP_ENGAGE, self._on_engage_request)
        node.create_service(Trigger, ESTOP_RESET, self._on_reset_request)

    def _now(self) -> int:
        return self._node.get_clock().now().nanoseconds

    def _log(self, level: str, text: str) -> None:
        """Log now, or after the next step's samples while the node steps."""
        self._lines.append((level, text))
        if not self.stepping():
            self.log_change()

    def _engaged(self, source: str) -> None:
        self._log(
            'error', f'e-stop engaged ({source}): safe state at both sites until it is reset here'
        )

    def _on_topic(self, msg: Bool) -> None:
        if self.latch.on_input(bool(msg.data), self._now(), 'topic'):
            self._engaged('topic')

    def _on_engage_request(
        self, request: Trigger.Request, response: Trigger.Response
    ) -> Trigger.Response:
        if self.latch.engage(self._now(), 'service'):
            self._engaged('service')
            response.message = 'e-stop engaged'
        else:
            response.message = 'e-stop was engaged already'
        response.success = True
        return response

    def _on_reset_request(
        self, request: Trigger.Request, response: Trigger.Response
    ) -> Trigger.Response:
        link_up = self.link_up() if self.stepping() else True
        response.success, response.message = self.latch.reset(self._now(), link_up)
        self._log('info' if response.success else 'warning', response.message)
        return response

    def update(self, t_ns: int, link_up: bool, remote_status: int, active: bool) -> bool:
        """Judge step ``t_ns`` (:meth:`SafetySupervisor.update`); return whether the safe
        state was entered or left."""
        sup = self.supervisor
        before = sup.reasons
        changed = sup.update(t_ns, link_up=link_up, remote_status=remote_status, active=active)
        self._reasons_changed = self._reasons_changed or sup.reasons != before
        return changed

    def log_change(self) -> None:
        """Write the pending log lines: e-stop requests, and a change of the reasons since
        the last call. A stepping node calls it once its step's samples are published."""
        log = self._node.get_logger()
        if self._reasons_changed:
            self._reasons_changed = False
            sup = self.supervisor
            text = f'safe state ({", ".join(sup.reasons)}): {self._action}'
            if sup.reasons == ('inactive',):
                self._lines.append(('warning', text))
            elif sup.safe:
                self._lines.append(('error', text))
            else:
                self._lines.append(('info', 'safe state left: normal operation'))
        lines, self._lines = self._lines, []
        for level, text in lines:  # one call site per severity (rclpy requires it)
            if level == 'error':
                log.error(text)
            elif level == 'warning':
                log.warning(text)
            else:
                log.info(text)

    @property
    def status(self) -> int:
        """Coupling status of the site's next sample."""
        return self.supervisor.status

    def diagnostic(self) -> DiagnosticStatus:
        """``<site>: e-stop``: ERROR while an e-stop (own or remote) holds the site, WARN
        in the safe state for another reason, else OK."""
        sup, latch = self.supervisor, self.latch
        if latch.engaged:
            level, message = DiagnosticStatus.ERROR, 'e-stop engaged here: safe state'
        elif 'remote_estop' in sup.reasons:
            level, message = DiagnosticStatus.ERROR, 'e-stop of the other site: safe state'
        elif sup.safe:
            level, message = DiagnosticStatus.WARN, f'safe state: {", ".join(sup.reasons)}'
        else:
            level, message = DiagnosticStatus.OK, 'running'
        values = (
            ('engaged', latch.engaged),
            ('source', latch.source),
            ('engaged_at_s', f'{latch.engaged_ns * 1e-9:.6f}'),
            ('released_at_s', f'{latch.released_ns * 1e-9:.6f}'),
            ('engagements', latch.engagements),
            ('status', status_name(sup.status)),
            ('remote_status', status_name(sup.remote_status)),
            ('safe_state', sup.safe),
            ('reasons', ','.join(sup.reasons)),
            ('safe_since_s', f'{sup.safe_since_ns * 1e-9:.6f}'),
        )
        return DiagnosticStatus(
            level=level,
            name=self.name,
            hardware_id='safety',
            message=message,
            values=[KeyValue(key=k, value=str(v)) for k, v in values],
        )
