# SPDX-License-Identifier: Apache-2.0
"""The secured site-to-site link: WireGuard keys, tunnel, firewall and a fail-closed start.

Only the two sites can join the link: each site holds an X25519 key pair
(:func:`write_site_keys`, ``fcev keys``) and knows the other site's public key; the
coupling crosses a WireGuard tunnel between them (:func:`tunnel_up`), DDS is bound to the
tunnel address alone (:func:`fcev_bringup.dds.fastdds_profile`), a firewall
(:func:`firewall_ruleset`) accepts on the outer interface only the peer's WireGuard
packets and on the tunnel only the peer's DDS ports, and every DDS process is started
through a gate (:func:`require_secure_start`, ``python -m fcev_bringup.wireguard exec``)
that refuses to start it unless the tunnel interface exists, is up, carries the
configured address, has a peer, and the process's DDS profile binds to that address
only. A broken configuration therefore stops the site instead of letting it talk in
the clear.

Kernel WireGuard (``ip link add <if> type wireguard``) on real hosts; the userspace
``wireguard-go`` where the kernel has no WireGuard (the two-host harness). The control
socket of ``wireguard-go`` is ``/var/run/wireguard/<ifname>.sock`` in every network
namespace (the directory is not per namespace), so each interface needs its own name.

Keys are WireGuard's: raw 32-byte X25519 keys, base64. Key files are 0600 in a 0700
directory, and a private key file that others can read is refused.

Run as a program::

    python -m fcev_bringup.wireguard exec --interface wg0 --address 10.8.0.1 -- CMD ...

checks as :func:`require_secure_start` and then replaces itself with ``CMD`` (exit code
2 and one line naming the problem otherwise).
"""

from __future__ import annotations

import argparse
import base64
import binascii
import ipaddress
import json
import os
import signal
import stat
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography.hazmat.primitives.asymmetric.x25519 import X25519PrivateKey
from cryptography.hazmat.primitives.serialization import (
    Encoding,
    NoEncryption,
    PrivateFormat,
    PublicFormat,
)

from fcev_common.contract import SITES

from .dds import PROFILE_VARIABLES, profile_allowlist
from .errors import FcevBringupError, ParameterError

__all__ = [
    'KEY_BYTES',
    'WG_PORT',
    'SiteLink',
    'Tunnel',
    'WireGuardError',
    'firewall_ruleset',
    'firewall_up',
    'generate_keypair',
    'key_paths',
    'load_private_key',
    'load_public_key',
    'main',
    'public_key_of',
    'render_config',
    'require_interface',
    'require_secure_start',
    'tunnel_up',
    'write_site_keys',
]

#: Length of a WireGuard (X25519) key [B].
KEY_BYTES = 32
#: WireGuard's customary UDP port.
WG_PORT = 51820
#: Tunnel MTU [B]: WireGuard's default, enough for the coupling samples (a few hundred B).
MTU = 1420
_SOCKET_DIR = Path('/var/run/wireguard')
_IFNAMSIZ = 16


class WireGuardError(FcevBringupError):
    """Missing or unsafe keys, a tunnel that cannot be set up, or an insecure start."""


# -- keys ---------------------------------------------------------------------------------


def generate_keypair() -> tuple[str, str]:
    """A new X25519 key pair as WireGuard writes it: ``(private, public)``, base64."""
    key = X25519PrivateKey.generate()
    private = key.private_bytes(Encoding.Raw, PrivateFormat.Raw, NoEncryption())
    public = key.public_key().public_bytes(Encoding.Raw, PublicFormat.Raw)
    return base64.b64encode(private).decode(), base64.b64encode(public).decode()


def _decode_key(text: str, what: str) -> bytes:
    try:
        raw = base64.b64decode(text.strip(), validate=True)
    except (binascii.Error, ValueError):
        raw = b''
    if len(raw) != KEY_BYTES:
        raise WireGuardError(f'{what}: not a WireGuard key ({KEY_BYTES} bytes, base64)')
    return raw


def public_key_of(private: str) -> str:
    """The public key (base64) of a private key (base64)."""
    raw = _decode_key(private, 'private key')
    public = X25519PrivateKey.from_private_bytes(raw).public_key()
    return base64.b64encode(public.public_bytes(Encoding.Raw, PublicFormat.Raw)).decode()


def key_paths(directory: Path, site: str) -> tuple[Path, Path]:
    """``(<dir>/<site>.key, <dir>/<site>.pub)``: a site's private and public key files."""
    if site not in SITES:
        raise ParameterError('site', site, '-', ' or '.join(SITES))
    directory = Path(directory)
    return directory / f'{site}.key', directory / f'{site}.pub'


def _write_secret(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` with mode 0600 from its creation on (temp file, rename)."""
    tmp = path.with_name(f'.{path.name}.tmp{os.getpid()}')
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, text.encode())
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)


def write_site_keys(site: str, directory: Path, *, force: bool = False) -> tuple[Path, Path]:
    """Create the key pair of ``site`` in ``directory`` (0700; files 0600).

    Parameters
    ----------
    site : str
        ``site1`` or ``site2``.
    directory : Path
        Created with mode 0700 if missing; an existing one must not be accessible by
        group or others.
    force : bool
        Replace existing key files of the site (otherwise they are refused).

    Returns
    -------
    (Path, Path)
        The private and the public key file. Give the public one to the other site.
    """
    private_path, public_path = key_paths(directory, site)
    directory = Path(directory)
    if not directory.exists():
        directory.mkdir(mode=0o700, parents=True)
        os.chmod(directory, 0o700)
    if not directory.is_dir():
        raise WireGuardError(f'{directory}: not a directory')
    mode = stat.S_IMODE(directory.stat().st_mode)
    if mode & 0o077:
        raise WireGuardError(
            f'{directory}: key directory is accessible by group or others (mode {mode:04o}); '
            'chmod 700 it or choose a new directory'
        )
    for path in (private_path, public_path):
        if path.exists() and not force:
            raise WireGuardError(f'{path} exists already: --force replaces it')
    private, public = generate_keypair()
    _write_secret(private_path, private + '\n')
    _write_secret(public_path, public + '\n')
    return private_path, public_path


def load_private_key(path: Path) -> str:
    """Read a private key file; refused when missing, malformed or readable by others."""
    path = Path(path)
    try:
        info = path.stat()
        text = path.read_text()
    except FileNotFoundError:
        raise WireGuardError(
            f'{path}: private key file missing (create it with fcev keys)'
        ) from None
    except OSError as exc:
        raise WireGuardError(f'{path}: cannot read the private key ({exc.strerror})') from None
    mode = stat.S_IMODE(info.st_mode)
    if mode & 0o077:
        raise WireGuardError(
            f'{path}: private key is accessible by group or others (mode {mode:04o}, must be 0600)'
        )
    _decode_key(text, str(path))
    return text.strip()


def load_public_key(path: Path) -> str:
    """Read a public key file (base64)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise WireGuardError(f'{path}: cannot read the public key ({exc.strerror})') from None
    _decode_key(text, str(path))
    return text.strip()


# -- the tunnel ---------------------------------------------------------------------------


@dataclass(frozen=True)
class SiteLink:
    """One site's end of the tunnel.

    Attributes
    ----------
    site : str
        ``site1`` or ``site2``.
    interface : str
        Tunnel interface name (``wg0``; unique per machine with ``wireguard-go``).
    address : str
        This site's tunnel address (IPv4); DDS binds to it alone.
    peer_address : str
        The other site's tunnel address.
    private_key : Path
        This site's private key file.
    peer_public_key : Path
        The other site's public key file.
    endpoint : str
        The other site's outer address and WireGuard port, ``host:port``.
    uplink : str
        This site's outer interface (the one WireGuard's UDP leaves by), for the firewall.
    listen_port : int
        This site's WireGuard UDP port.
    prefix_len : int
        Prefix length of the tunnel subnet.
    keepalive_s : int
        WireGuard persistent keepalive [s] (keeps NAT mappings open; 0 = off).
    """

    site: str
    interface: str
    address: str
    peer_address: str
    private_key: Path
    peer_public_key: Path
    endpoint: str
    uplink: str
    listen_port: int = WG_PORT
    prefix_len: int = 24
    keepalive_s: int = 25

    def __post_init__(self) -> None:
        if self.site not in SITES:
            raise ParameterError('site', self.site, '-', ' or '.join(SITES))
        if not self.interface or len(self.interface) >= _IFNAMSIZ or '/' in self.interface:
            raise ParameterError(
                'interface', self.interface, '-', f'an interface name of 1 to {_IFNAMSIZ - 1} chars'
            )
        for name in ('address', 'peer_address'):
            try:
                ipaddress.IPv4Address(getattr(self, name))
            except ValueError:
                raise ParameterError(name, getattr(self, name), '-', 'an IPv4 address') from None
        host, sep, port = self.endpoint.rpartition(':')
        if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ParameterError('endpoint', self.endpoint, '-', 'HOST:PORT, port in [1, 65535]')
        if not 0 < int(self.listen_port) < 65536:
            raise ParameterError('listen_port', self.listen_port, '-', 'an integer in [1, 65535]')
        if not 8 <= int(self.prefix_len) <= 32:
            raise ParameterError('prefix_len', self.prefix_len, '-', 'an integer in [8, 32]')
        if not 0 <= int(self.keepalive_s) <= 65535:
            raise ParameterError('keepalive_s', self.keepalive_s, 's', 'an integer in [0, 65535]')


def render_config(link: SiteLink) -> str:
    """The ``wg setconf`` document of ``link`` (reads both keys; refuses bad ones).

    The peer's allowed IPs are its tunnel address alone: a packet from the tunnel is
    accepted only when it is authenticated by the peer's key *and* comes from the peer's
    tunnel address.
    """
    private = load_private_key(link.private_key)
    peer = load_public_key(link.peer_public_key)
    if peer == public_key_of(private):
        raise WireGuardError(
            f'{link.peer_public_key}: is the public key of this site ({link.private_key}); '
            "give the other site's public key"
        )
    lines = [
        '[Interface]',
        f'PrivateKey = {private}',
        f'ListenPort = {int(link.listen_port)}',
        '',
        '[Peer]',
        f'PublicKey = {peer}',
        f'AllowedIPs = {link.peer_address}/32',
        f'Endpoint = {link.endpoint}',
    ]
    if link.keepalive_s:
        lines.append(f'PersistentKeepalive = {int(link.keepalive_s)}')
    return '\n'.join(lines) + '\n'


def _run(cmd: Sequence[str], netns: str | None, stdin: str | None = None) -> str:
    full = ['ip', 'netns', 'exec', netns, *cmd] if netns else list(cmd)
    try:
        done = subprocess.run(full, input=stdin, capture_output=True, text=True, timeout=30)
    except FileNotFoundError:
        raise WireGuardError(f'{cmd[0]} is not installed (wireguard-tools, iproute2)') from None
    if done.returncode != 0:
        shown = ' '.join(cmd[:4])
        raise WireGuardError(f'{shown}: {done.stderr.strip() or f"exit {done.returncode}"}')
    return done.stdout


class Tunnel:
    """A running tunnel interface (:func:`tunnel_up`); :meth:`down` removes it."""

    def __init__(self, link: SiteLink, netns: str | None, process: subprocess.Popen | None) -> None:
        self.link = link
        self.netns = netns
        self.process = process

    def down(self) -> None:
        """Remove the interface (idempotent): stop ``wireguard-go`` or delete the link."""
        if self.process is not None:
            if self.process.poll() is None:
                self.process.send_signal(signal.SIGTERM)
                try:
                    self.process.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    self.process.kill()
                    self.process.wait()
            self.process = None
            (_SOCKET_DIR / f'{self.link.interface}.sock').unlink(missing_ok=True)
        else:
            try:
                _run(['ip', 'link', 'del', self.link.interface], self.netns)
            except WireGuardError:
                pass  # already gone


def tunnel_up(
    link: SiteLink,
    *,
    netns: str | None = None,
    userspace: bool = False,
    log: Path | None = None,
) -> Tunnel:
    """Create the tunnel interface of ``link``, configure it, give it its address, bring it up.

    Parameters
    ----------
    link : SiteLink
        The site's end of the tunnel. Its keys are read first: a missing or unsafe key
        stops here, before any interface exists.
    netns : str, optional
        Network namespace to create it in (default: the current one).
    userspace : bool
        ``wireguard-go`` (kept in the foreground as a child process) instead of kernel
        WireGuard.
    log : Path, optional
        Output of ``wireguard-go``.

    Returns
    -------
    Tunnel
        Handle with :meth:`Tunnel.down`.
    """
    config = render_config(link)
    name = link.interface
    process = None
    if userspace:
        sock = _SOCKET_DIR / f'{name}.sock'
        if sock.exists():
            raise WireGuardError(f'{sock} exists: another wireguard-go runs interface {name}')
        cmd = ['wireguard-go', '-f', name]
        full = ['ip', 'netns', 'exec', netns, *cmd] if netns else cmd
        out = open(log, 'w') if log is not None else subprocess.DEVNULL
        try:
            process = subprocess.Popen(
                full,
                stdout=out,
                stderr=subprocess.STDOUT,
                env={**os.environ, 'WG_PROCESS_FOREGROUND': '1', 'LOG_LEVEL': 'error'},
            )
        except FileNotFoundError:
            raise WireGuardError('wireguard-go is not installed') from None
        finally:
            if log is not None:
                out.close()
        deadline = time.monotonic() + 10.0
        while not sock.exists():
            if process.poll() is not None or time.monotonic() > deadline:
                Tunnel(link, netns, process).down()
                raise WireGuardError(
                    f'wireguard-go {name} did not start'
                    + (f': see {log}' if log is not None else '')
                )
            time.sleep(0.02)
    else:
        _run(['ip', 'link', 'add', name, 'type', 'wireguard'], netns)
    tunnel = Tunnel(link, netns, process)
    try:
        _run(['wg', 'setconf', name, '/dev/stdin'], netns, stdin=config)
        _run(['ip', 'addr', 'add', f'{link.address}/{link.prefix_len}', 'dev', name], netns)
        _run(['ip', 'link', 'set', name, 'mtu', str(MTU), 'up'], netns)
    except BaseException:
        tunnel.down()
        raise
    return tunnel


def firewall_ruleset(link: SiteLink) -> str:
    """nftables ruleset of a site: drop by default, the peer's WireGuard and DDS accepted.

    Input: loopback; on ``link.uplink`` UDP to this site's WireGuard port from the
    peer's outer address; on the tunnel UDP from the peer's tunnel address (WireGuard
    delivers a packet with that source only if the peer's key sealed it); everything
    else is dropped. That includes DDS packets that reach the tunnel address through the
    outer interface: Linux accepts a packet for any of its addresses on any interface,
    and Fast DDS binds to the address, not to the interface. The tunnel rule is not
    narrowed to the RTPS well-known ports: the readers of rmw_fastrtps also listen on
    unique-flow ports from 7000 up, and large discovery messages arrive as IP fragments
    (only the first one carries the UDP ports).

    Output: a packet with the tunnel address as source leaves by the tunnel or loopback
    only, so nothing the DDS sockets send can go out in the clear.
    """
    peer_outer = link.endpoint.rpartition(':')[0]
    return f"""table inet fcev_link
delete table inet fcev_link
table inet fcev_link {{
    chain input {{
        type filter hook input priority filter; policy drop;
        iifname "lo" accept
        iifname "{link.uplink}" ip saddr {peer_outer} udp dport {int(link.listen_port)} accept
        iifname "{link.interface}" ip saddr {link.peer_address} ip protocol udp accept
    }}
    chain output {{
        type filter hook output priority filter; policy accept;
        ip saddr {link.address} oifname != {{ "lo", "{link.interface}" }} drop
    }}
}}
"""


def firewall_up(link: SiteLink, *, netns: str | None = None) -> None:
    """Load :func:`firewall_ruleset` with ``nft`` (replacing an earlier ``fcev_link`` table)."""
    _run(['nft', '-f', '/dev/stdin'], netns, stdin=firewall_ruleset(link))


# -- the fail-closed start ----------------------------------------------------------------


def require_interface(interface: str, address: str) -> None:
    """Raise :class:`WireGuardError` unless ``interface`` exists here, is up, carries
    ``address`` and has a WireGuard peer (checked in the caller's network namespace)."""
    done = subprocess.run(
        ['ip', '-j', 'addr', 'show', 'dev', interface], capture_output=True, text=True
    )
    found = json.loads(done.stdout) if done.returncode == 0 and done.stdout.strip() else []
    if not found:
        raise WireGuardError(
            f'tunnel interface {interface} is absent: refusing to start DDS in the clear'
        )
    info = found[0]
    if 'UP' not in info.get('flags', ()):
        raise WireGuardError(f'tunnel interface {interface} is down: refusing to start DDS')
    local = {a.get('local') for a in info.get('addr_info', ()) if a.get('family') == 'inet'}
    if address not in local:
        raise WireGuardError(
            f'tunnel interface {interface} does not carry {address} '
            f'(has {", ".join(sorted(a for a in local if a)) or "none"}): refusing to start DDS'
        )
    peers = subprocess.run(['wg', 'show', interface, 'peers'], capture_output=True, text=True)
    if peers.returncode != 0 or not peers.stdout.strip():
        raise WireGuardError(
            f'{interface} is not a configured WireGuard interface (no peer): refusing to start DDS'
        )


def require_secure_start(interface: str, address: str, env: Mapping[str, str]) -> None:
    """Raise :class:`WireGuardError` unless a DDS process with ``env`` may start.

    The tunnel interface as :func:`require_interface`; the environment names a Fast DDS
    profile (:data:`fcev_bringup.dds.PROFILE_VARIABLES`) whose every transport is bound
    to ``address`` alone, and keeps the ROS layer away from the transports
    (``ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT``: under ``LOCALHOST`` rmw_fastrtps
    replaces the profile's transports; no ``ROS_STATIC_PEERS``, no discovery server).
    """
    require_interface(interface, address)
    files = {env.get(v) for v in PROFILE_VARIABLES} - {None, ''}
    if len(files) != 1:
        raise WireGuardError(
            f'set {" and ".join(PROFILE_VARIABLES)} to one Fast DDS profile bound to '
            f'{address}: refusing to start DDS'
        )
    (profile,) = files
    allowed = profile_allowlist(Path(profile))
    if allowed != {address}:
        raise WireGuardError(
            f'{profile}: DDS must be bound to {address} alone, the profile allows '
            f'{", ".join(sorted(allowed)) or "every interface"}: refusing to start DDS'
        )
    if env.get('ROS_AUTOMATIC_DISCOVERY_RANGE') != 'SYSTEM_DEFAULT':
        raise WireGuardError(
            'ROS_AUTOMATIC_DISCOVERY_RANGE must be SYSTEM_DEFAULT (other values let the ROS '
            'layer change the transports): refusing to start DDS'
        )
    for key in ('ROS_STATIC_PEERS', 'ROS_DISCOVERY_SERVER', 'ROS_LOCALHOST_ONLY'):
        if env.get(key):
            raise WireGuardError(f'{key} is set: refusing to start DDS')


def main(argv: Sequence[str] | None = None) -> int:
    """``exec --interface IF --address A -- CMD ...``: start CMD only on a secured link."""
    parser = argparse.ArgumentParser(
        prog='python -m fcev_bringup.wireguard',
        description='Start a DDS process only if the WireGuard link is in place.',
    )
    sub = parser.add_subparsers(dest='command', required=True)
    ex = sub.add_parser('exec', help='check the tunnel and the DDS profile, then run CMD')
    ex.add_argument('--interface', required=True, help='tunnel interface, e.g. wg0')
    ex.add_argument('--address', required=True, help="this site's tunnel address")
    ex.add_argument('cmd', nargs=argparse.REMAINDER, help='-- the command to run')
    args = parser.parse_args(argv)
    cmd = args.cmd[1:] if args.cmd[:1] == ['--'] else args.cmd
    if not cmd:
        parser.error('no command given after --')
    try:
        require_secure_start(args.interface, args.address, os.environ)
    except FcevBringupError as exc:
        print(f'fcev secure start: error: {exc}', file=sys.stderr, flush=True)
        return 2
    try:
        os.execvp(cmd[0], cmd)
    except OSError as exc:
        print(f'fcev secure start: error: cannot run {cmd[0]}: {exc.strerror}', file=sys.stderr)
        return 2
    return 0  # not reached


if __name__ == '__main__':
    raise SystemExit(main())
