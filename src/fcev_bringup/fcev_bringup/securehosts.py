# SPDX-License-Identifier: Apache-2.0
"""The secured link on the two emulated hosts (:class:`fcev_bringup.netns.TwoHosts`).

:class:`SecuredHosts` turns the two namespaces of the harness into the two sites of a
secured link (:mod:`fcev_bringup.wireguard`, ``docs/two_sites.md``):

* a ``wireguard-go`` tunnel per site (interface ``<prefix>w1`` / ``<prefix>w2``, each
  name its own: the control socket directory is shared by all namespaces), tunnel
  addresses ``10.251.0.1`` and ``.2``, the WireGuard UDP crossing the delay line, so the
  delay stays beneath the tunnel;
* the nftables firewall of each site (drop policy);
* each site's DDS profile rewritten to the tunnel addresses (bound to the tunnel address
  alone, static peers on the tunnel addresses);
* every process started through the fail-closed gate
  (``python -m fcev_bringup.wireguard exec``).

With ``outsider=True`` a third host joins the link: site 2's end of the delay line is
moved into a LAN namespace with a bridge, site 2 and the outsider's namespace are
attached to the bridge by veth pairs, and the underlay becomes a /24 (site 1
``.1``, site 2 ``.2``, the outsider ``.3``), so the outsider can reach both sites'
outer and tunnel addresses and they could answer it, as on a shared LAN. It holds no
site key. :meth:`SecuredHosts.start_outsider` runs a process there.

:meth:`SecuredHosts.start_captures` records every frame that crosses the delay line
(at its site-2 end) and every packet on site 1's tunnel interface (the plaintext inside
the tunnel) with raw ``AF_PACKET`` sockets (:func:`capture`), for the check that no
coupling value crosses the link in the clear.

Run as a program (root, inside the namespace)::

    python -m fcev_bringup.securehosts capture --interface IF --out FILE

writes ``uint32 length`` + frame records until SIGINT or SIGTERM.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import struct
import subprocess
import sys
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from .dds import dds_environment, fastdds_profile
from .errors import FcevBringupError
from .wireguard import (
    WG_PORT,
    SiteLink,
    Tunnel,
    WireGuardError,
    firewall_up,
    key_paths,
    render_config,
    tunnel_up,
)

__all__ = [
    'OUTSIDER_ADDRESS',
    'SecuredHosts',
    'TUNNEL_SUBNET',
    'capture',
    'main',
    'read_capture',
]

#: First three octets of the tunnel subnet (site 1 ``.1``, site 2 ``.2``).
TUNNEL_SUBNET = '10.251.0'
#: The outsider's address on the shared LAN (``outsider=True``).
OUTSIDER_ADDRESS = '.3'
_ETH_P_ALL = 0x0003
_RECORD = struct.Struct('<I')


def _ip(*args: str) -> None:
    done = subprocess.run(['ip', *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise WireGuardError(f'ip {" ".join(args)}: {done.stderr.strip()}')


def _gate(interface: str, address: str, cmd: Sequence[str]) -> list[str]:
    return [
        sys.executable,
        '-m',
        'fcev_bringup.wireguard',
        'exec',
        '--interface',
        interface,
        '--address',
        address,
        '--',
        *cmd,
    ]


class SecuredHosts:
    """WireGuard, firewall, profiles and the start gate on the harness's two hosts.

    Parameters
    ----------
    hosts
        A :class:`fcev_bringup.netns.TwoHosts` whose namespaces and link are set up
        (uses its ``hosts`` and ``work_dir``).
    keys : Path
        Key directory holding ``site1.key``, ``site1.pub``, ``site2.key``, ``site2.pub``
        (``fcev keys``). Each site reads its own private key and the other's public key.
    outsider : bool
        Attach a third namespace to the link (see the module docstring).
    """

    def __init__(self, hosts: Any, keys: Path, *, outsider: bool = False) -> None:
        self.hosts = hosts
        self.keys = Path(keys)
        self.outsider = bool(outsider)
        h1, h2 = hosts.hosts['site1'], hosts.hosts['site2']
        self.prefix = h1.tap[:-1]
        self.underlay = h1.address.rpartition('.')[0]
        self.lan_netns = f'{self.prefix}_lan' if outsider else None
        self.outsider_netns = f'{self.prefix}_out' if outsider else None
        self.outsider_address = f'{self.underlay}{OUTSIDER_ADDRESS}'
        self.links = {}
        for i, (site, host, other) in enumerate((('site1', h1, h2), ('site2', h2, h1))):
            private, _ = key_paths(self.keys, site)
            _, peer_public = key_paths(self.keys, other.site)
            self.links[site] = SiteLink(
                site=site,
                interface=f'{self.prefix}w{i + 1}',
                address=f'{TUNNEL_SUBNET}.{i + 1}',
                peer_address=f'{TUNNEL_SUBNET}.{2 - i}',
                private_key=private,
                peer_public_key=peer_public,
                endpoint=f'{other.address}:{WG_PORT}',
                uplink=host.tap,
            )
        self._tunnels: list[Tunnel] = []
        self._procs: list[subprocess.Popen] = []
        self._netns: list[str] = []

    # -- setup and teardown -----------------------------------------------------
    def up(self) -> SecuredHosts:
        """Set everything up (see the class); on an error what was set up is removed."""
        try:
            for link in self.links.values():
                render_config(link)  # both sites' keys are read before anything changes
            if self.outsider:
                self._attach_outsider()
            for site, link in self.links.items():
                netns = self.hosts.hosts[site].netns
                self._tunnels.append(
                    tunnel_up(
                        link,
                        netns=netns,
                        userspace=True,
                        log=self.hosts.work_dir / f'wireguard_{site}.log',
                    )
                )
                firewall_up(link, netns=netns)
                (self.hosts.work_dir / f'fastdds_{site}.xml').write_text(
                    fastdds_profile(link.address, link.peer_address)
                )
        except BaseException:
            self.close()
            raise
        return self

    def _attach_outsider(self) -> None:
        h1, h2 = self.hosts.hosts['site1'], self.hosts.hosts['site2']
        lan, out = self.lan_netns, self.outsider_netns
        for netns in (lan, out):
            _ip('netns', 'add', netns)
            self._netns.append(netns)
            _ip('-n', netns, 'link', 'set', 'lo', 'up')
        # site 2's end of the delay line goes onto the LAN's bridge
        _ip('-n', h2.netns, 'link', 'set', h2.tap, 'netns', lan)
        _ip('-n', lan, 'link', 'add', 'br0', 'type', 'bridge')
        _ip('-n', lan, 'link', 'set', h2.tap, 'master', 'br0', 'up')
        ends = (
            (h2.netns, h2.tap, f'{self.prefix}l2'),
            (out, f'{self.prefix}o', f'{self.prefix}l3'),
        )
        for netns, name, port in ends:
            _ip(
                'link',
                'add',
                name,
                'netns',
                netns,
                'type',
                'veth',
                'peer',
                'name',
                port,
                'netns',
                lan,
            )
            _ip('-n', lan, 'link', 'set', port, 'master', 'br0', 'up')
            _ip('-n', netns, 'link', 'set', name, 'up')
        _ip('-n', lan, 'link', 'set', 'br0', 'up')
        _ip('-n', h1.netns, 'addr', 'del', f'{h1.address}/30', 'dev', h1.tap)
        _ip('-n', h1.netns, 'addr', 'add', f'{h1.address}/24', 'dev', h1.tap)
        _ip('-n', h2.netns, 'addr', 'add', f'{h2.address}/24', 'dev', h2.tap)
        _ip('-n', out, 'addr', 'add', f'{self.outsider_address}/24', 'dev', f'{self.prefix}o')
        # the outsider knows the sites' tunnel addresses and routes them to their hosts
        for site, host in (('site1', h1), ('site2', h2)):
            _ip('-n', out, 'route', 'add', f'{self.links[site].address}/32', 'via', host.address)

    def close(self) -> None:
        """Stop the outsider's processes, the captures and the tunnels (idempotent)."""
        for p in self._procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in self._procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        self._procs.clear()
        for tunnel in self._tunnels:
            tunnel.down()
        self._tunnels.clear()

    def remove_namespaces(self) -> None:
        """Delete the LAN and outsider namespaces (after the delay line has stopped)."""
        for netns in self._netns:
            subprocess.run(['ip', 'netns', 'delete', netns], capture_output=True)
        self._netns.clear()

    # -- processes ----------------------------------------------------------------
    def command(self, site: str, cmd: Sequence[str]) -> list[str]:
        """``cmd`` behind the fail-closed gate of ``site`` (its tunnel and its address)."""
        link = self.links[site]
        return _gate(link.interface, link.address, cmd)

    def stop_tunnel(self, site: str) -> None:
        """Take the tunnel of ``site`` away (its interface vanishes): a broken link."""
        for tunnel in self._tunnels:
            if tunnel.link.site == site:
                tunnel.down()

    def outsider_environment(self, base: Mapping[str, str]) -> dict[str, str]:
        """DDS environment of the outsider: its profile bound to its own address, the
        initial peers both sites' tunnel and outer addresses (it knows them all)."""
        profile = self.hosts.work_dir / 'fastdds_outsider.xml'
        peers = [link.address for link in self.links.values()]
        peers += [host.address for host in self.hosts.hosts.values()]
        profile.write_text(fastdds_profile(self.outsider_address, peers))
        log_dir = self.hosts.work_dir / 'ros_log_outsider'
        return dds_environment(base, profile, self.hosts.domain_id, log_dir)

    def start_outsider(
        self, name: str, cmd: Sequence[str], base: Mapping[str, str] | None = None
    ) -> subprocess.Popen:
        """Run ``cmd`` in the outsider's namespace with :meth:`outsider_environment`;
        output to ``<work_dir>/<name>.log``."""
        if self.outsider_netns is None:
            raise FcevBringupError('no outsider: SecuredHosts(outsider=True)')
        env = self.outsider_environment(os.environ if base is None else base)
        return self._popen(self.outsider_netns, name, cmd, env)

    def start_captures(self) -> dict[str, Path]:
        """Capture at the delay line (site 2's end) and on site 1's tunnel interface.

        Returns
        -------
        dict
            ``{"link": file, "tunnel": file}`` (:func:`read_capture`).
        """
        h2 = self.hosts.hosts['site2']
        at_line = (self.lan_netns or h2.netns, h2.tap)
        tunnel = (self.hosts.hosts['site1'].netns, self.links['site1'].interface)
        files = {}
        for key, (netns, interface) in (('link', at_line), ('tunnel', tunnel)):
            files[key] = self.hosts.work_dir / f'capture_{key}.bin'
            cmd = [
                sys.executable,
                '-m',
                'fcev_bringup.securehosts',
                'capture',
                '--interface',
                interface,
                '--out',
                str(files[key]),
            ]
            self._popen(netns, f'capture_{key}', cmd, os.environ)
        return files

    def _popen(
        self, netns: str, name: str, cmd: Sequence[str], env: Mapping[str, str]
    ) -> subprocess.Popen:
        with (self.hosts.work_dir / f'{name}.log').open('w') as log:
            proc = subprocess.Popen(
                ['ip', 'netns', 'exec', netns, *cmd],
                env=dict(env),
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        self._procs.append(proc)
        return proc


# -- capture --------------------------------------------------------------------------


def capture(interface: str, out: Path) -> int:
    """Write every frame seen on ``interface`` (both directions) to ``out`` until SIGTERM.

    Returns
    -------
    int
        Number of frames written.
    """
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(_ETH_P_ALL))
    sock.bind((interface, 0))
    sock.settimeout(0.2)
    count = 0
    with open(out, 'wb') as f:
        print('capturing', flush=True)
        while not stop:
            try:
                frame = sock.recv(65536)
            except (TimeoutError, InterruptedError):
                continue
            f.write(_RECORD.pack(len(frame)) + frame)
            count += 1
    sock.close()
    return count


def read_capture(path: Path) -> Iterator[bytes]:
    """The frames of a :func:`capture` file."""
    data = Path(path).read_bytes()
    at = 0
    while at + _RECORD.size <= len(data):
        (n,) = _RECORD.unpack_from(data, at)
        at += _RECORD.size
        yield data[at : at + n]
        at += n


def main(argv: Sequence[str] | None = None) -> int:
    """``capture --interface IF --out FILE``."""
    parser = argparse.ArgumentParser(prog='python -m fcev_bringup.securehosts')
    sub = parser.add_subparsers(dest='command', required=True)
    cap = sub.add_parser('capture', help='record every frame of an interface')
    cap.add_argument('--interface', required=True)
    cap.add_argument('--out', type=Path, required=True)
    args = parser.parse_args(argv)
    try:
        count = capture(args.interface, args.out)
    except OSError as exc:
        print(f'capture: error: {args.interface}: {exc.strerror}', file=sys.stderr)
        return 2
    print(f'{count} frames', flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
