# SPDX-License-Identifier: Apache-2.0
"""The pieces of the secured link that need no network: site keys and their files, the
WireGuard configuration, the DDS profile bound to one address, the firewall ruleset and
the start gate's refusals (``fcev_bringup.wireguard``, ``fcev_bringup.dds``).

The namespace tests of the whole link are ``test/test_secure_link.py``.
"""

from __future__ import annotations

import base64
import os
import shutil
import stat
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import pytest

from fcev_bringup.cli import main
from fcev_bringup.dds import PROFILE_VARIABLES, dds_environment, fastdds_profile, profile_allowlist
from fcev_bringup.errors import ParameterError
from fcev_bringup.wireguard import (
    KEY_BYTES,
    SiteLink,
    WireGuardError,
    firewall_ruleset,
    load_private_key,
    public_key_of,
    render_config,
    require_interface,
    require_secure_start,
    write_site_keys,
)

NS = '{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}'


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.fixture
def keys(tmp_path):
    directory = tmp_path / 'keys'
    for site in ('site1', 'site2'):
        write_site_keys(site, directory)
    return directory


def _link(keys: Path, **changes) -> SiteLink:
    link = SiteLink(
        site='site1',
        interface='wg0',
        address='10.8.0.1',
        peer_address='10.8.0.2',
        private_key=keys / 'site1.key',
        peer_public_key=keys / 'site2.pub',
        endpoint='192.0.2.2:51820',
        uplink='eth0',
    )
    return replace(link, **changes)


# -- keys ---------------------------------------------------------------------------------


def test_site_keys_are_x25519_pairs_in_0600_files_of_a_0700_directory(keys):
    assert _mode(keys) == 0o700
    for site in ('site1', 'site2'):
        private = (keys / f'{site}.key').read_text().strip()
        public = (keys / f'{site}.pub').read_text().strip()
        assert _mode(keys / f'{site}.key') == _mode(keys / f'{site}.pub') == 0o600
        assert len(base64.b64decode(private)) == len(base64.b64decode(public)) == KEY_BYTES
        assert public_key_of(private) == public
    assert (keys / 'site1.key').read_text() != (keys / 'site2.key').read_text()


@pytest.mark.skipif(shutil.which('wg') is None, reason='wireguard-tools (wg) not installed')
def test_wireguard_derives_the_same_public_key(keys):
    private = (keys / 'site1.key').read_text()
    done = subprocess.run(['wg', 'pubkey'], input=private, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == (keys / 'site1.pub').read_text().strip()


def test_existing_keys_are_refused_without_force_and_replaced_with_it(keys):
    before = (keys / 'site1.key').read_text()
    with pytest.raises(WireGuardError, match=r'site1\.key exists already: --force'):
        write_site_keys('site1', keys)
    assert (keys / 'site1.key').read_text() == before
    write_site_keys('site1', keys, force=True)
    assert (keys / 'site1.key').read_text() != before
    assert _mode(keys / 'site1.key') == 0o600


def test_a_key_directory_open_to_others_is_refused(tmp_path):
    directory = tmp_path / 'open'
    directory.mkdir()
    os.chmod(directory, 0o755)
    with pytest.raises(WireGuardError, match=r'accessible by group or others \(mode 0755\)'):
        write_site_keys('site1', directory)
    assert not list(directory.iterdir())


def test_fcev_keys_writes_the_pair_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / 'k'
    assert main(['keys', '--site', 'site2', '--out', str(out)]) == 0
    public = (out / 'site2.pub').read_text().strip()
    assert public in capsys.readouterr().out
    assert main(['keys', '--site', 'site2', '--out', str(out)]) == 2
    assert 'site2.key exists already' in capsys.readouterr().err
    assert (out / 'site2.pub').read_text().strip() == public
    assert main(['keys', '--site', 'site2', '--out', str(out), '--force']) == 0
    assert (out / 'site2.pub').read_text().strip() != public


@pytest.mark.parametrize(
    ('damage', 'message'),
    [
        (lambda p: p.unlink(), 'private key file missing'),
        (lambda p: os.chmod(p, 0o644), r'accessible by group or others \(mode 0644'),
        (lambda p: p.write_text('c2hvcnQ=\n'), 'not a WireGuard key'),
    ],
    ids=['missing', 'readable_by_others', 'malformed'],
)
def test_a_bad_private_key_is_refused(keys, damage, message):
    path = keys / 'site1.key'
    damage(path)
    with pytest.raises(WireGuardError, match=message):
        load_private_key(path)


# -- WireGuard configuration --------------------------------------------------------------


def test_config_admits_only_the_peer_key_from_the_peer_tunnel_address(keys):
    text = render_config(_link(keys))
    assert f'PrivateKey = {(keys / "site1.key").read_text().strip()}' in text
    assert f'PublicKey = {(keys / "site2.pub").read_text().strip()}' in text
    assert 'AllowedIPs = 10.8.0.2/32\n' in text
    assert 'Endpoint = 192.0.2.2:51820\n' in text
    assert 'ListenPort = 51820\n' in text


def test_config_refuses_the_own_public_key_as_the_peer(keys):
    with pytest.raises(WireGuardError, match='is the public key of this site'):
        render_config(_link(keys, peer_public_key=keys / 'site1.pub'))


@pytest.mark.parametrize(
    ('field', 'value'),
    [
        ('site', 'site3'),
        ('interface', 'a' * 16),
        ('address', '10.8.0.300'),
        ('peer_address', 'host'),
        ('endpoint', '192.0.2.2'),
        ('listen_port', 0),
        ('prefix_len', 33),
    ],
    ids=['site', 'interface', 'address', 'peer_address', 'endpoint', 'listen_port', 'prefix'],
)
def test_a_bad_link_value_names_its_parameter(keys, field, value):
    with pytest.raises(ParameterError, match=field):
        _link(keys, **{field: value})


def test_firewall_drops_by_default_and_admits_only_the_peer():
    link = SiteLink(
        'site2', 'wg0', '10.8.0.2', '10.8.0.1', Path('k'), Path('p'), '198.51.100.1:51820', 'eth0'
    )
    rules = firewall_ruleset(link)
    assert 'chain input {\n        type filter hook input priority filter; policy drop;' in rules
    accepts = [line.strip() for line in rules.splitlines() if line.strip().endswith('accept')]
    assert accepts == [
        'iifname "lo" accept',
        'iifname "eth0" ip saddr 198.51.100.1 udp dport 51820 accept',
        'iifname "wg0" ip saddr 10.8.0.1 ip protocol udp accept',
    ]
    assert 'ip saddr 10.8.0.2 oifname != { "lo", "wg0" } drop' in rules


@pytest.mark.skipif(
    shutil.which('nft') is None or os.geteuid() != 0, reason='nft and root needed to parse'
)
def test_nft_accepts_the_firewall_ruleset():
    link = SiteLink(
        'site1', 'wg0', '10.8.0.1', '10.8.0.2', Path('k'), Path('p'), '192.0.2.2:51820', 'eth0'
    )
    done = subprocess.run(
        ['nft', '-c', '-f', '/dev/stdin'],
        input=firewall_ruleset(link),
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr


# -- the DDS profile ----------------------------------------------------------------------


def test_profile_binds_dds_to_the_own_address_without_multicast(tmp_path):
    path = tmp_path / 'p.xml'
    path.write_text(fastdds_profile('10.8.0.1', '10.8.0.2'))
    root = ET.parse(path).getroot()
    assert profile_allowlist(path) == {'10.8.0.1'}
    assert root.find(f'.//{NS}useBuiltinTransports').text == 'false'
    peers = {e.text for e in root.findall(f'.//{NS}initialPeersList//{NS}address')}
    assert peers == {'10.8.0.1', '10.8.0.2'}
    meta = [e.text for e in root.findall(f'.//{NS}metatrafficUnicastLocatorList//{NS}address')]
    assert meta == ['10.8.0.1']
    assert root.find(f'.//{NS}metatrafficMulticastLocatorList') is None
    assert '127.0.0.1' not in path.read_text()


@pytest.mark.parametrize(
    'edit',
    [
        lambda t: t.replace('<address>10.8.0.1</address>\n', '', 1),
        lambda t: t.replace('>false</useBuiltinTransports>', '>true</useBuiltinTransports>'),
    ],
    ids=['no_allowlist', 'builtin_transports'],
)
def test_a_profile_that_listens_everywhere_has_an_empty_allowlist(tmp_path, edit):
    path = tmp_path / 'p.xml'
    path.write_text(edit(fastdds_profile('10.8.0.1', '10.8.0.2')))
    assert profile_allowlist(path) == set()


def test_dds_environment_names_the_profile_for_fast_dds_2_and_3(tmp_path):
    env = dds_environment({'ROS_STATIC_PEERS': 'x'}, tmp_path / 'p.xml', 42, tmp_path)
    assert [env[v] for v in PROFILE_VARIABLES] == [str(tmp_path / 'p.xml')] * 2
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SYSTEM_DEFAULT'
    assert 'ROS_STATIC_PEERS' not in env


@pytest.mark.parametrize('value', ['10.8.0.1.5', 'wg0', ''], ids=['octets', 'name', 'empty'])
def test_profile_refuses_a_bad_address(value):
    with pytest.raises(ParameterError, match='own'):
        fastdds_profile(value, '10.8.0.2')


# -- the start gate -----------------------------------------------------------------------


def test_gate_refuses_an_absent_tunnel_interface():
    with pytest.raises(WireGuardError, match='fcevnone0 is absent: refusing to start DDS'):
        require_interface('fcevnone0', '10.8.0.1')


def test_gate_refuses_an_interface_without_the_address():
    with pytest.raises(WireGuardError, match='lo does not carry 10.8.0.1'):
        require_interface('lo', '10.8.0.1')


def test_gate_command_exits_2_without_running_the_command(tmp_path):
    marker = tmp_path / 'ran'
    done = subprocess.run(
        [
            sys.executable,
            '-m',
            'fcev_bringup.wireguard',
            'exec',
            '--interface',
            'fcevnone0',
            '--address',
            '10.8.0.1',
            '--',
            'touch',
            str(marker),
        ],
        capture_output=True,
        text=True,
        env={**os.environ, 'PYTHONPATH': os.pathsep.join(sys.path)},
    )
    assert done.returncode == 2
    assert 'fcevnone0 is absent' in done.stderr
    assert not marker.exists()


def test_gate_checks_the_profile_and_the_discovery_range(tmp_path, monkeypatch):
    """With the interface check passed, the environment alone decides."""
    monkeypatch.setattr('fcev_bringup.wireguard.require_interface', lambda *a: None)
    good = tmp_path / 'good.xml'
    good.write_text(fastdds_profile('10.8.0.1', '10.8.0.2'))
    other = tmp_path / 'other.xml'
    other.write_text(fastdds_profile('10.250.0.1', '10.250.0.2'))
    env = dds_environment({}, good, 42, tmp_path)
    require_secure_start('wg0', '10.8.0.1', env)
    cases = [
        ({k: v for k, v in env.items() if k not in PROFILE_VARIABLES}, 'to one Fast DDS profile'),
        ({**env, PROFILE_VARIABLES[1]: str(other)}, 'to one Fast DDS profile'),
        (dds_environment({}, other, 42, tmp_path), r'the profile allows 10\.250\.0\.1'),
        ({**env, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}, 'must be SYSTEM_DEFAULT'),
        ({**env, 'ROS_STATIC_PEERS': '192.0.2.9'}, 'ROS_STATIC_PEERS is set'),
    ]
    for case, message in cases:
        with pytest.raises(WireGuardError, match=message):
            require_secure_start('wg0', '10.8.0.1', case)


# -- the findings of docs/two_sites.md -----------------------------------------------------

DOCS = Path(__file__).resolve().parents[3] / 'docs' / 'two_sites.md'


@pytest.mark.skipif(not DOCS.is_file(), reason='docs/two_sites.md is not in this tree')
def test_the_documented_firewall_ends_in_a_drop_policy_and_is_the_generated_one():
    text = DOCS.read_text()
    start = text.index('```\ntable inet fcev_link\n') + 4
    documented = text[start : text.index('```', start)]
    assert 'chain input {\n        type filter hook input priority filter; policy drop;' in (
        documented
    )
    link = SiteLink(
        'site1', 'wg0', '10.8.0.1', '10.8.0.2', Path('k'), Path('p'), '192.0.2.2:51820', 'eth0'
    )
    assert documented == firewall_ruleset(link).replace('192.0.2.2', '<B>')


def _fastdds_library() -> Path | None:
    found = sorted(Path(sys.prefix, 'lib').glob('libfastrtps.so.*'))
    return found[-1] if found else None


@pytest.mark.skipif(_fastdds_library() is None, reason='libfastrtps is not in the venv')
def test_sros2_is_unavailable_as_the_pinned_fast_dds_has_no_security_plugins():
    """A Fast DDS built with security names its builtin plugins (``builtin.PKI-DH``,
    ``builtin.AES-GCM-GMAC``) in the library; the docs must not offer SROS2 on it."""
    data = _fastdds_library().read_bytes()
    assert b'TRANSPORT_UDPV4' in data  # the search reads the right library
    assert b'builtin.PKI-DH' not in data and b'builtin.AES-GCM-GMAC' not in data
    assert 'built without the security plugins' in DOCS.read_text()
