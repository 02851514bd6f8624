# SPDX-License-Identifier: Apache-2.0
"""The coupling contract agrees with the message definitions and is consistent in itself."""

from __future__ import annotations

import pytest

from fcev_common import contract
from fcev_common.typestore import fcev_typestore
from fcev_msgs import msg as fcev_msg


def _message_class(type_name: str) -> type:
    package, kind, name = type_name.split('/')
    assert (package, kind) == ('fcev_msgs', 'msg')
    return getattr(fcev_msg, name)


@pytest.mark.parametrize('direction', contract.DIRECTIONS, ids=contract.DIRECTION_NAMES)
def test_coupling_fields_are_the_float64_fields_of_the_message_after_header_and_seq(direction):
    fields = _message_class(direction.message_type).get_fields_and_field_types()
    assert list(fields) == ['header', 'seq', *direction.fields, 'status']
    assert all(fields[name] == 'double' for name in direction.fields)


@pytest.mark.parametrize('direction', contract.DIRECTIONS, ids=contract.DIRECTION_NAMES)
def test_the_status_codes_of_the_coupling_messages_are_the_contract_s_status_names(direction):
    cls = _message_class(direction.message_type)
    assert cls.get_fields_and_field_types()['status'] == 'uint8'
    codes = {name: getattr(cls, f'STATUS_{name.upper()}') for name in contract.COUPLING_STATUS}
    assert codes == {name: i for i, name in enumerate(contract.COUPLING_STATUS)}
    assert cls().status == codes['running']  # a sample built without a status is running
    assert contract.COUPLING_CONTRACT_VERSION == 2


def test_the_two_directions_run_opposite_ways_between_the_two_sites():
    forward, backward = contract.DIRECTIONS
    assert (forward.name, backward.name) == contract.DIRECTION_NAMES
    assert (forward.sender, forward.receiver) == (backward.receiver, backward.sender)
    assert {forward.sender, backward.sender} == set(contract.SITES)
    assert forward.name == f'{forward.sender}_to_{forward.receiver}'
    assert backward.name == f'{backward.sender}_to_{backward.receiver}'


@pytest.mark.parametrize('site', contract.SITES)
def test_a_site_sends_on_its_out_topic_and_receives_the_other_direction_on_its_in_topic(site):
    topics = contract.site_topics(site)
    sent, received = contract.sent_by(site), contract.received_by(site)
    assert sent is not received and sent.sender == received.receiver == site
    assert sent.topic_out == topics.out == f'/{site}/coupling/out'
    assert received.topic_in == topics.incoming == f'/{site}/coupling/in'
    assert received.topic_estimate == topics.estimate == f'/{site}/coupling/estimate'
    assert contract.direction(sent.name) is sent


def test_unknown_names_are_refused_with_the_known_ones():
    with pytest.raises(KeyError, match='site1_to_site2'):
        contract.direction('site1_to_site3')
    with pytest.raises(KeyError, match='site3'):
        contract.site_topics('site3')


def test_bag_topics_are_unique_and_their_types_are_known_to_the_typestore():
    names = [topic for topic, _ in contract.BAG_TOPICS]
    assert len(names) == len(set(names))
    store = fcev_typestore()
    assert all(msgtype in store.types for _, msgtype in contract.BAG_TOPICS)
    coupling = {
        t: m
        for d in contract.DIRECTIONS
        for t, m in contract.BAG_TOPICS
        if t in (d.topic_out, d.topic_in, d.topic_estimate) and m == d.message_type
    }
    assert len(coupling) == 6
    assert (contract.LINK_STATISTICS_TOPIC, 'fcev_msgs/msg/LinkStatistics') in contract.BAG_TOPICS
