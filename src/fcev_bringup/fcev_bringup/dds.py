# SPDX-License-Identifier: Apache-2.0
"""DDS configuration of an emulated host of the two-site setup (:mod:`fcev_bringup.twohost`).

Each site's namespace runs DDS as a real host of a two-lab setup would
(``docs/two_sites.md``): UDPv4 only, bound to the host's address on the link alone
(interface allowlist), multicast discovery off, static initial peers (the other site and
this host's own address), and reliable writers that announce their history every 100 ms
so that samples lost on the link are repaired within about a round trip.

The Fast DDS of the pinned wheels (2.14) reads its XML profile from
``FASTRTPS_DEFAULT_PROFILES_FILE``; ``FASTDDS_DEFAULT_PROFILES_FILE`` is the name of
Fast DDS 3 and is ignored by 2.14. :func:`dds_environment` sets both
(:data:`PROFILE_VARIABLES`).
"""

from __future__ import annotations

import ipaddress
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path

from .errors import FcevBringupError, ParameterError

__all__ = [
    'MAX_PARTICIPANTS',
    'PROFILE_VARIABLES',
    'dds_environment',
    'fastdds_profile',
    'profile_allowlist',
]

#: Environment variables naming the Fast DDS XML profile: Fast DDS 2.x, Fast DDS 3.x.
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
#: DDS participants (processes) per host the initial peers reach (``maxInitialPeersRange``).
MAX_PARTICIPANTS = 8
_NS = '{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}'


def fastdds_profile(own: str, peer: str | Sequence[str]) -> str:
    """Fast DDS XML profile: UDPv4 bound to ``own`` only, no multicast, static peers.

    Parameters
    ----------
    own : str
        This host's address on the link (the tunnel address on a secured link): the
        only interface DDS uses. Every socket is bound to it, and the processes of the
        host reach each other through it too (the kernel delivers locally).
    peer : str or sequence of str
        The other site's address (or several addresses to try).

    Returns
    -------
    str
        The XML document (default participant profile).

    Notes
    -----
    The transport's ``interfaceWhiteList`` holds ``own`` alone: Fast DDS binds its
    sockets to that address (without it, to 0.0.0.0, every interface) and announces
    only it. The metatraffic unicast locator on ``own`` replaces the default locators,
    so no multicast locator is created; participants then find each other only through
    the initial peers (ports from the RTPS well-known port formula for participant ids
    0 .. ``maxInitialPeersRange`` - 1).

    Reliable writers announce their history every 100 ms (``heartbeatPeriod``; Fast
    DDS's default is 3 s), so that samples lost on the link — a cut, a dropped packet —
    are repaired within about one round trip plus 100 ms instead of seconds, during
    which the in-order delivery of a reliable reader holds back every later sample.
    """
    peers = [peer] if isinstance(peer, str) else list(peer)
    for name, value in (('own', own), *(('peer', p) for p in peers)):
        try:
            ipaddress.IPv4Address(value)
        except ValueError:
            raise ParameterError(name, value, '-', 'an IPv4 address') from None
    initial = ''.join(
        f'            <locator><udpv4><address>{a}</address></udpv4></locator>\n'
        for a in (*peers, own)
    )
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>fcev_udpv4</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>{MAX_PARTICIPANTS}</maxInitialPeersRange>
        <interfaceWhiteList>
          <address>{own}</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="fcev_two_sites" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>fcev_udpv4</transport_id>
        </userTransports>
        <builtin>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>{own}</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
{initial}          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="fcev_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
"""


def profile_allowlist(path: Path) -> set[str]:
    """Addresses a Fast DDS profile binds DDS to (empty: every interface).

    Every transport descriptor must list addresses in its ``interfaceWhiteList`` and the
    participant must not add the builtin transports (they listen everywhere); otherwise
    the result is empty. The union of the descriptors' addresses is returned.
    """
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise FcevBringupError(f'{path}: cannot read the Fast DDS profile ({exc})') from None
    descriptors = root.findall(f'.//{_NS}transport_descriptor')
    builtin = [e.text.strip().lower() for e in root.iter(f'{_NS}useBuiltinTransports')]
    if not descriptors or builtin != ['false']:
        return set()
    addresses: set[str] = set()
    for descriptor in descriptors:
        listed = {(e.text or '').strip() for e in descriptor.findall(f'{_NS}interfaceWhiteList/*')}
        if not listed:
            return set()
        addresses |= listed
    return addresses


def dds_environment(
    base: Mapping[str, str], profile: Path, domain_id: int, log_dir: Path
) -> dict[str, str]:
    """Environment of a DDS process on an emulated host.

    Parameters
    ----------
    base : mapping
        Environment to start from (PATH, AMENT_PREFIX_PATH, LD_LIBRARY_PATH, ...).
    profile : Path
        Fast DDS XML profile of the host (:func:`fastdds_profile`), named in both
        :data:`PROFILE_VARIABLES`.
    domain_id : int
        ROS domain id shared by both hosts.
    log_dir : Path
        ``ROS_LOG_DIR``.
    """
    env = dict(base)
    for key in (
        'ROS_STATIC_PEERS',
        'ROS_LOCALHOST_ONLY',
        'RMW_FASTRTPS_USE_QOS_FROM_XML',
        'ROS_DISCOVERY_SERVER',
    ):
        env.pop(key, None)
    env.update(
        {
            'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp',
            'ROS_DOMAIN_ID': str(int(domain_id)),
            'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SYSTEM_DEFAULT',
            'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4',
            **{name: str(profile) for name in PROFILE_VARIABLES},
            'ROS_LOG_DIR': str(log_dir),
            'PYTHONUNBUFFERED': '1',
        }
    )
    return env
