# SPDX-License-Identifier: Apache-2.0
"""DDS configuration of an emulated host of the two-site setup (:mod:`fcev_bringup.twohost`).

Each site's namespace runs DDS as a real host of a two-lab setup would
(``docs/two_sites.md``): UDPv4 only, multicast discovery off, static initial peers (the
other site and this host's loopback), and reliable writers that announce their history
every 100 ms so that samples lost on the link are repaired within about a round trip.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

__all__ = ['dds_environment', 'fastdds_profile']


def fastdds_profile(own: str, peer: str) -> str:
    """Fast DDS XML profile: UDPv4 only, no multicast, static peers.

    Parameters
    ----------
    own : str
        This host's address on the link (unicast discovery locators listen on it).
    peer : str
        The other site's address.

    Returns
    -------
    str
        The XML document (default participant profile).

    Notes
    -----
    The metatraffic unicast locator list with an empty locator replaces the default
    locators, so no multicast locator is created; participants then find each other
    only through the initial peers (ports from the RTPS well-known port formula for
    participant ids 0 .. ``maxInitialPeersRange`` - 1).

    Reliable writers announce their history every 100 ms (``heartbeatPeriod``; Fast
    DDS's default is 3 s), so that samples lost on the link — a cut, a dropped packet —
    are repaired within about one round trip plus 100 ms instead of seconds, during
    which the in-order delivery of a reliable reader holds back every later sample.
    """
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>fcev_udpv4</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>8</maxInitialPeersRange>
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
            <locator/>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>{peer}</address></udpv4></locator>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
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


def dds_environment(
    base: Mapping[str, str], profile: Path, domain_id: int, log_dir: Path
) -> dict[str, str]:
    """Environment of a DDS process on an emulated host.

    Parameters
    ----------
    base : mapping
        Environment to start from (PATH, AMENT_PREFIX_PATH, LD_LIBRARY_PATH, ...).
    profile : Path
        Fast DDS XML profile of the host (:func:`fastdds_profile`).
    domain_id : int
        ROS domain id shared by both hosts.
    log_dir : Path
        ``ROS_LOG_DIR``.
    """
    env = dict(base)
    for key in (
        'ROS_STATIC_PEERS',
        'ROS_LOCALHOST_ONLY',
        'FASTRTPS_DEFAULT_PROFILES_FILE',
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
            'FASTDDS_DEFAULT_PROFILES_FILE': str(profile),
            'ROS_LOG_DIR': str(log_dir),
            'PYTHONUNBUFFERED': '1',
        }
    )
    return env
