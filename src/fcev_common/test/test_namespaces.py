# SPDX-License-Identifier: Apache-2.0
"""Names under a namespace: nodes use relative names, bags keep the un-namespaced ones.

The contract states every topic once, as it is named in a root-namespace platform and in
the bag; :func:`~fcev_common.contract.relative` is what a node creates, and
:func:`~fcev_common.contract.unnamespaced` is what a namespaced recorder writes. The
lock-step protocol's step topics and node names follow the node's namespace.
"""

from __future__ import annotations

import pytest

from fcev_common import contract
from fcev_common.lockstep import is_step_topic, node_name, step_topic


@pytest.mark.parametrize('topic', [t for t, _ in contract.BAG_TOPICS])
def test_a_relative_topic_resolves_back_to_its_bag_name_in_every_namespace(topic):
    name = contract.relative(topic)
    assert not name.startswith('/')
    for namespace in ('/', '/a', '/fleet/b'):
        resolved = f'{namespace.rstrip("/")}/{name}'
        assert contract.unnamespaced(resolved, namespace) == topic


def test_a_topic_outside_the_namespace_has_no_bag_name():
    assert contract.unnamespaced('/b/site1/coupling/out', '/a') is None
    assert contract.unnamespaced('/ab/site1/coupling/out', '/a') is None  # not a prefix match
    assert contract.unnamespaced('/clock', '/a') is None


def test_the_bag_layout_holds_both_observer_statuses_and_the_parameter_changes():
    topics = dict(contract.BAG_TOPICS)
    for site in contract.SITES:
        assert topics[contract.site_topics(site).observer_status] == contract.OBSERVER_STATUS_TYPE
    assert topics[contract.PARAMETER_CHANGES_TOPIC] == contract.PARAMETER_CHANGES_TYPE
    assert set(contract.STATES) <= set(topics)
    assert contract.CLOCK_TOPIC not in topics


@pytest.mark.parametrize(
    ('node', 'topic'),
    [
        ('/site1', '/fcev/step_done/site1'),
        ('/a/site1', '/a/fcev/step_done/site1'),
        ('/fleet/b/observer_site2', '/fleet/b/fcev/step_done/observer_site2'),
    ],
    ids=['root', 'namespace', 'nested'],
)
def test_a_nodes_step_topic_lies_in_its_namespace(node, topic):
    assert step_topic(node) == topic
    assert is_step_topic(topic)
    assert not is_step_topic(f'{topic.rsplit("/fcev/", 1)[0]}/site1/coupling/out')


class _Named:
    def __init__(self, namespace: str) -> None:
        self._namespace = namespace

    def get_namespace(self) -> str:
        return self._namespace


@pytest.mark.parametrize(
    ('namespace', 'name', 'full'),
    [
        ('/', 'site1', '/site1'),
        ('/a', 'site1', '/a/site1'),
        ('/a', '/site1', '/site1'),
    ],
    ids=['root', 'relative-in-namespace', 'absolute'],
)
def test_node_names_are_relative_to_the_namespace_unless_absolute(namespace, name, full):
    assert node_name(_Named(namespace), name) == full
