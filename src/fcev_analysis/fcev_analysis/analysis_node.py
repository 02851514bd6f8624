# SPDX-License-Identifier: Apache-2.0
"""Analysis node: analyses results directories on request and publishes their summary.

The node wraps :func:`fcev_analysis.report.analyze`. With ``directory`` set it analyses
that directory at start; the service ``/analysis/analyze`` (``fcev_msgs/srv/Analyze``)
analyses any directory on request. Every successful analysis writes the report under
``<directory>/report/`` and publishes an ``fcev_msgs/msg/AnalysisSummary`` on
``/analysis/summary`` (reliable, transient local, depth 1: a late subscriber gets the
last summary). An analysis error gives ``success: false`` and its one-line message; at
start it is logged, and with ``shutdown_after_analysis`` the process exits with code 2.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy

from fcev_common.entry import run_nodes
from fcev_common.parameters import ConfigError, Param, declare
from fcev_msgs.msg import AnalysisSummary, EnergyRow, IndicatorRow
from fcev_msgs.srv import Analyze

from .defaults import STUDY_LAMBDA_PER_S
from .errors import FcevAnalysisError
from .report import analyze

if TYPE_CHECKING:
    from collections.abc import Sequence

    from .report import AnalysisResult

__all__ = [
    'ENERGY_MESSAGE_FIELDS',
    'PARAMETERS',
    'SUMMARY_QOS',
    'AnalysisNode',
    'main',
    'summary_message',
]

SERVICE = '/analysis/analyze'
#: Each field of the summary's ``fcev_msgs/EnergyRow`` and the field of
#: :class:`fcev_analysis.energy.EnergyRow` (column of the report's energy table) it carries.
ENERGY_MESSAGE_FIELDS = {
    'hydrogen': 'hydrogen_g',
    'fuel_cell_energy': 'fuel_cell_energy_kj',
    'battery_energy': 'battery_energy_kj',
    'source_energy': 'source_energy_kj',
    'final_soc': 'final_soc',
    'distance': 'distance_m',
}
SUMMARY_TOPIC = '/analysis/summary'

PARAMETERS = (
    Param(
        'directory',
        '',
        'Results directory to analyse at start; empty waits for calls of /analysis/analyze [path].',
    ),
    Param(
        'window_s',
        [600.0, 800.0],
        'Time window [start, stop] of the time-series figures, 0 <= start < stop, floats [s].',
    ),
    Param(
        'study_lambda',
        STUDY_LAMBDA_PER_S,
        'Gain of the observer runs in the study '
        "transparency group set (the study's 0.5 by default) [1/s].",
        low=0.0,
        high=1e3,
    ),
    Param(
        'groups',
        [''],
        'Extra transparency group set: run ids or DELAY_MS/COMPENSATOR[/LAMBDA] '
        '(at least two); [""] for none; applies to every analysis [-].',
    ),
    Param(
        'shutdown_after_analysis',
        False,
        'Exit after the analysis of directory at start '
        '(code 0 on success, 2 on an analysis error) [-].',
    ),
)

# The last summary stays available to subscribers that join later.
SUMMARY_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
)


def _window(value: Sequence[float]) -> tuple[float, float]:
    if not (
        len(value) == 2 and all(math.isfinite(x) for x in value) and 0.0 <= value[0] < value[1]
    ):
        raise ConfigError(
            f'parameter window_s = {list(value)!r}: must be a pair [start, stop] '
            'with 0 <= start < stop [s]'
        )
    return float(value[0]), float(value[1])


def summary_message(result: AnalysisResult) -> AnalysisSummary:
    """The summary message of an analysis (header stamp left for the publisher)."""
    msg = AnalysisSummary(directory=str(result.directory), report=str(result.html))
    msg.indicators = [
        IndicatorRow(run_id=r.run_id, signal=r.signal, p=float(r.p), p_n=float(r.p_n))
        for r in result.indicators
    ]
    msg.energy = [
        EnergyRow(run_id=r.run_id, **{m: getattr(r, f) for m, f in ENERGY_MESSAGE_FIELDS.items()})
        for r in result.energy
    ]
    return msg


class AnalysisNode(Node):
    """Serves ``/analysis/analyze`` and publishes ``/analysis/summary``.

    Attributes
    ----------
    exit_code : int
        0, or 2 after an analysis error at start with ``shutdown_after_analysis``.
    """

    def __init__(self) -> None:
        super().__init__('analysis')
        p = declare(self, PARAMETERS)
        self._window_s = _window(p['window_s'])
        self._study_lambda = p['study_lambda']
        self._groups = [g for g in p['groups'] if g] or None
        if self._groups is not None and len(self._groups) < 2:
            raise ConfigError(
                f'parameter groups = {p["groups"]!r}: must name at least two runs '
                '(run ids or DELAY_MS/COMPENSATOR[/LAMBDA]), or be [""] for none'
            )
        self._directory = p['directory']
        self._shutdown_after = p['shutdown_after_analysis']
        if self._shutdown_after and not self._directory:
            raise ConfigError('parameter shutdown_after_analysis = True: needs directory')
        self.exit_code = 0
        self._pub = self.create_publisher(AnalysisSummary, SUMMARY_TOPIC, SUMMARY_QOS)
        self.create_service(Analyze, SERVICE, self._on_analyze)
        self._start_timer = (
            self.create_timer(0.0, self._analyze_at_start) if self._directory else None
        )

    def analyze(self, directory: str) -> tuple[bool, str, str]:
        """Analyse ``directory``, publish its summary; return ``(success, message, report)``."""
        log = self.get_logger()
        if not directory:
            return False, 'directory: must name a results directory', ''
        log.info(f'analysing {directory}')
        try:
            result = analyze(
                directory,
                groups=self._groups,
                window_s=self._window_s,
                study_lambda=self._study_lambda,
            )
        except FcevAnalysisError as err:
            message = str(err).replace('\n', ' ')
            log.error(f'analysis of {directory} failed: {message}')
            return False, message, ''
        msg = summary_message(result)
        msg.header.stamp = self.get_clock().now().to_msg()
        self._pub.publish(msg)
        message = (
            f'analysed {len(result.energy)} runs of {result.directory}: '
            f'{len(result.indicators)} indicators, report {result.html}'
        )
        log.info(message)
        return True, message, str(result.html)

    def _on_analyze(self, request: Analyze.Request, response: Analyze.Response) -> Analyze.Response:
        response.success, response.message, response.report = self.analyze(request.directory)
        return response

    def _analyze_at_start(self) -> None:
        self._start_timer.cancel()
        self.destroy_timer(self._start_timer)
        ok, _, _ = self.analyze(self._directory)
        if self._shutdown_after:
            self.exit_code = 0 if ok else 2
            self.context.try_shutdown()


def main(argv=None) -> int:
    nodes: list[AnalysisNode] = []

    def factory() -> list[AnalysisNode]:
        nodes.append(AnalysisNode())
        return nodes

    code = run_nodes('analysis', __doc__.split('\n\n')[0], PARAMETERS, factory, argv)
    return code or (nodes[0].exit_code if nodes else 0)


if __name__ == '__main__':
    raise SystemExit(main())
