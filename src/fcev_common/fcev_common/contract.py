# SPDX-License-Identifier: Apache-2.0
"""The coupling contract of the two sites: directions, coupling fields, topics, compensators.

Every module that names a link direction, a coupling topic or a compensator kind takes it
from here, so each of these facts is stated once. No ``rclpy`` and no message import:
message types are named as in bags and type stores (``fcev_msgs/msg/Site1Coupling``).

Directions
    ``site1_to_site2`` carries site 1's :data:`SITE1_COUPLING_FIELDS` (torque demand,
    source power) in ``fcev_msgs/msg/Site1Coupling``; ``site2_to_site1`` carries site 2's
    :data:`SITE2_COUPLING_FIELDS` (vehicle speed, power request) in
    ``fcev_msgs/msg/Site2Coupling``.
Topics of a site ``s`` (:func:`site_topics`)
    ``/s/coupling/out``: the samples the site sends (stamp = sample time);
    ``/s/coupling/in``: the other site's samples as they arrive through the link;
    ``/s/coupling/estimate``: the observer's estimate of the other site's samples;
    ``/s/observer/status``: that observer's status.
    Shared: :data:`LINK_STATISTICS_TOPIC`, :data:`DIAGNOSTICS_TOPIC`,
    :data:`PARAMETER_CHANGES_TOPIC`, :data:`CLOCK_TOPIC`.
Names and namespaces
    The names here are those of a platform in the root namespace, which are also the
    names in a run's bag (:data:`BAG_TOPICS`). Nodes create every topic but
    :data:`CLOCK_TOPIC` relative to their namespace (:func:`relative`), so a platform
    started under ``/a`` uses ``/a/site1/coupling/out``, ``/a/diagnostics`` and so on, and
    two platforms share a domain without crosstalk; its recorder writes the names without
    the namespace (:func:`unnamespaced`), so every bag has one layout. ``/clock`` stays
    absolute (rclpy's time source subscribes to it by that name): a namespaced platform
    remaps it for every process, ``-r /clock:=/a/clock``.
Compensator kinds (:data:`COMPENSATOR_KINDS`)
    ``none`` (zero-order hold of the newest sample), ``sliding`` (the sliding-surface
    observer), ``extrapolation`` (polynomial predictor), ``model_based`` (local model
    copy corrected by the delayed samples), ``model_aligned`` (the same, aligned with an
    ideal link's exchange); the position in the tuple is the kind code of the compiled
    compensator kernel. :data:`MODEL_COPY_KINDS` run a local model copy.
Coupling status (:data:`COUPLING_STATUS`, contract version :data:`COUPLING_CONTRACT_VERSION`)
    Every coupling sample carries the operating state of its sender in ``status``:
    ``running``, ``safe_state`` or ``estop``, the position in the tuple being the code
    (the ``STATUS_*`` constants of the messages). A site whose newest received sample
    says ``estop`` enters its own safe state (``docs/design.md``, "Coupling status").
E-stop of a site node (:data:`ESTOP_TOPIC`, :data:`ESTOP_ENGAGE`, :data:`ESTOP_RESET`)
    Private names of the node: for ``site1``, ``/site1/estop`` (``std_msgs/msg/Bool``, true
    latches), ``/site1/estop/engage`` and ``/site1/estop/reset`` (``std_srvs/srv/Trigger``).
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = [
    'BAG_TOPICS',
    'CLOCK_TOPIC',
    'COMPENSATOR_KINDS',
    'COUPLING_CONTRACT_VERSION',
    'COUPLING_STATUS',
    'DIAGNOSTICS_TOPIC',
    'DIRECTIONS',
    'DIRECTION_NAMES',
    'Direction',
    'ESTOP_ENGAGE',
    'ESTOP_RESET',
    'ESTOP_SERVICES',
    'ESTOP_TOPIC',
    'LIFECYCLE_TRANSITIONS',
    'LINK_STATISTICS_TOPIC',
    'MODEL_COPY_KINDS',
    'OBSERVER_STATUS_TYPE',
    'PARAMETER_CHANGES_TOPIC',
    'PARAMETER_CHANGES_TYPE',
    'SITE1_COUPLING_FIELDS',
    'SITE1_TO_SITE2',
    'SITE2_COUPLING_FIELDS',
    'SITE2_TO_SITE1',
    'SITES',
    'STATES',
    'STATE_TOPICS',
    'SiteTopics',
    'StateTopics',
    'direction',
    'received_by',
    'relative',
    'sent_by',
    'site_topics',
    'unnamespaced',
]

#: The two sites (node names and topic namespaces).
SITES: tuple[str, str] = ('site1', 'site2')
#: Name of the direction from site 1 to site 2.
SITE1_TO_SITE2 = 'site1_to_site2'
#: Name of the direction from site 2 to site 1.
SITE2_TO_SITE1 = 'site2_to_site1'
#: Coupling fields site 1 sends: total torque demand [N*m], source power [W].
SITE1_COUPLING_FIELDS: tuple[str, str] = ('torque_demand', 'source_power')
#: Coupling fields site 2 sends: vehicle speed [m/s], power request [W].
SITE2_COUPLING_FIELDS: tuple[str, str] = ('vehicle_speed', 'power_request')

#: Compensator kinds of the receiving sides; the index is the kernel's kind code.
COMPENSATOR_KINDS: tuple[str, ...] = (
    'none',
    'sliding',
    'extrapolation',
    'model_based',
    'model_aligned',
)
#: The kinds that run a local copy of the remote site's model (``fcev_observer.model_copy``).
MODEL_COPY_KINDS: tuple[str, ...] = ('model_based', 'model_aligned')

#: Names of the coupling status codes; the index is the code in the messages' ``status``.
COUPLING_STATUS: tuple[str, str, str] = ('running', 'safe_state', 'estop')
#: Version of the coupling messages: 1 the values, 2 added ``status`` (last field).
COUPLING_CONTRACT_VERSION = 2
#: E-stop input of a site node (``std_msgs/msg/Bool``; true latches, false is ignored).
ESTOP_TOPIC = '~/estop'
#: Service that latches the e-stop (``std_srvs/srv/Trigger``).
ESTOP_ENGAGE = '~/estop/engage'
#: Service that releases a latched e-stop; refused while the link is down.
ESTOP_RESET = '~/estop/reset'
#: The e-stop services by action (``fcev estop ACTION``).
ESTOP_SERVICES: dict[str, str] = {'engage': ESTOP_ENGAGE, 'reset': ESTOP_RESET}
#: Transitions of the managed nodes, by their lifecycle_msgs labels (``fcev lifecycle``).
LIFECYCLE_TRANSITIONS: tuple[str, ...] = (
    'configure',
    'activate',
    'deactivate',
    'cleanup',
    'shutdown',
)

#: Link statistics of both directions (``fcev_msgs/msg/LinkStatistics``).
LINK_STATISTICS_TOPIC = '/link/statistics'
#: Diagnostics of every node (``diagnostic_msgs/msg/DiagnosticArray``).
DIAGNOSTICS_TOPIC = '/diagnostics'
#: Simulated time (``rosgraph_msgs/msg/Clock``); absolute, see the module documentation.
CLOCK_TOPIC = '/clock'
#: Parameter changes accepted at run time, one message per change request of a node.
PARAMETER_CHANGES_TOPIC = '/parameter_changes'
#: Type of :data:`PARAMETER_CHANGES_TOPIC`: ``node`` the changed node, ``stamp`` the time
#: on its clock from which the new values apply, ``changed_parameters`` the new values.
PARAMETER_CHANGES_TYPE = 'rcl_interfaces/msg/ParameterEvent'
#: Type of a site's observer status topic (one message per received signal and period).
OBSERVER_STATUS_TYPE = 'fcev_msgs/msg/ObserverStatus'


def relative(topic: str) -> str:
    """``topic`` relative to the node namespace: ``/site1/coupling/out`` ->
    ``site1/coupling/out`` (resolves to ``/<ns>/site1/coupling/out`` in namespace ``<ns>``)."""
    return topic.lstrip('/')


def unnamespaced(topic: str, namespace: str) -> str | None:
    """The name of the fully qualified ``topic`` without ``namespace`` (a node namespace,
    ``/`` or ``/a/b``): ``/a/site1/coupling/out`` -> ``/site1/coupling/out``; ``None``
    when the topic is outside the namespace."""
    prefix = namespace.rstrip('/') + '/'
    return '/' + topic[len(prefix) :] if topic.startswith(prefix) else None


class SiteTopics(NamedTuple):
    """Coupling topics of one site (see the module documentation)."""

    out: str
    incoming: str
    estimate: str
    observer_status: str


def site_topics(site: str) -> SiteTopics:
    """Coupling topics of ``site`` (``site1`` or ``site2``)."""
    if site not in SITES:
        raise KeyError(f'unknown site {site!r}; sites: {", ".join(SITES)}')
    return SiteTopics(
        f'/{site}/coupling/out',
        f'/{site}/coupling/in',
        f'/{site}/coupling/estimate',
        f'/{site}/observer/status',
    )


class Direction(NamedTuple):
    """One direction of the coupling link.

    Attributes
    ----------
    name : str
        ``site1_to_site2`` or ``site2_to_site1``.
    sender, receiver : str
        Sending and receiving site.
    message_type : str
        Type of the coupling samples, e.g. ``fcev_msgs/msg/Site1Coupling``.
    fields : tuple of str
        Coupling fields of the message, in message order.
    topic_out : str
        Topic the sender publishes its samples on (``/site1/coupling/out``).
    topic_in : str
        Topic the samples arrive on at the receiver (``/site2/coupling/in``).
    topic_estimate : str
        Topic of the receiver's estimate of the samples (``/site2/coupling/estimate``).
    """

    name: str
    sender: str
    receiver: str
    message_type: str
    fields: tuple[str, ...]
    topic_out: str
    topic_in: str
    topic_estimate: str


def _link(sender: str, receiver: str, message_type: str, fields: tuple[str, ...]) -> Direction:
    """The direction from ``sender`` to ``receiver``, named and with its topics."""
    to = site_topics(receiver)
    return Direction(
        f'{sender}_to_{receiver}',
        sender,
        receiver,
        message_type,
        fields,
        site_topics(sender).out,
        to.incoming,
        to.estimate,
    )


#: The two directions, ``site1_to_site2`` first (the order of every per-direction axis).
DIRECTIONS: tuple[Direction, Direction] = (
    _link('site1', 'site2', 'fcev_msgs/msg/Site1Coupling', SITE1_COUPLING_FIELDS),
    _link('site2', 'site1', 'fcev_msgs/msg/Site2Coupling', SITE2_COUPLING_FIELDS),
)
#: Names of :data:`DIRECTIONS`, in the same order.
DIRECTION_NAMES: tuple[str, str] = (SITE1_TO_SITE2, SITE2_TO_SITE1)


def _find(key: str, value: str) -> Direction:
    for d in DIRECTIONS:
        if getattr(d, key) == value:
            return d
    listed = ', '.join(f'{d.name} ({d.sender} -> {d.receiver})' for d in DIRECTIONS)
    raise KeyError(f'no direction with {key} {value!r}; directions: {listed}')


def direction(name: str) -> Direction:
    """The direction called ``name`` (``site1_to_site2`` or ``site2_to_site1``)."""
    return _find('name', name)


def sent_by(site: str) -> Direction:
    """The direction whose samples ``site`` sends."""
    return _find('sender', site)


def received_by(site: str) -> Direction:
    """The direction whose samples ``site`` receives."""
    return _find('receiver', site)


class StateTopics(NamedTuple):
    """Model state topics of the sites, by model (:data:`STATES`)."""

    fuel_cell: str
    battery: str
    battery_power: str
    driver: str
    motor: str
    vehicle: str


#: Model state topics of the sites: site 1's fuel cell, battery (``sensor_msgs`` state and
#: power), driver; site 2's motors and vehicle.
STATES = StateTopics(
    '/site1/fuel_cell/state',
    '/site1/battery/state',
    '/site1/battery/power',
    '/site1/driver/state',
    '/site2/motor/state',
    '/site2/vehicle/state',
)
#: Model state topics of the sites and their message types.
STATE_TOPICS: tuple[tuple[str, str], ...] = tuple(
    zip(
        STATES,
        (
            'fcev_msgs/msg/FuelCellState',
            'sensor_msgs/msg/BatteryState',
            'fcev_msgs/msg/BatteryPower',
            'fcev_msgs/msg/DriverState',
            'fcev_msgs/msg/MotorState',
            'fcev_msgs/msg/VehicleState',
        ),
    )
)

#: Topics of a run's bag and their message types (``docs/design.md``, "Bag layout"): per
#: direction the sent, the received and the estimated samples, then the states, the
#: observers' status, the link statistics, the diagnostics and the parameter changes.
BAG_TOPICS: tuple[tuple[str, str], ...] = (
    *(
        (topic, d.message_type)
        for d in DIRECTIONS
        for topic in (d.topic_out, d.topic_in, d.topic_estimate)
    ),
    *STATE_TOPICS,
    *((site_topics(s).observer_status, OBSERVER_STATUS_TYPE) for s in SITES),
    (LINK_STATISTICS_TOPIC, 'fcev_msgs/msg/LinkStatistics'),
    (DIAGNOSTICS_TOPIC, 'diagnostic_msgs/msg/DiagnosticArray'),
    (PARAMETER_CHANGES_TOPIC, PARAMETER_CHANGES_TYPE),
)
