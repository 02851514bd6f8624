# SPDX-License-Identifier: Apache-2.0
"""Two emulated hosts: network namespaces joined by a delayed Ethernet link.

:class:`TwoHosts` creates two Linux network namespaces, one per site, each with its own
loopback and one Ethernet interface on a /30. The interfaces are the two ends of a
user-space delay line (:mod:`fcev_bringup.delayline`), so every packet between the
hosts crosses a link with a one-way delay per direction; the link can be cut and
restored. Each host gets the DDS configuration of a real host of a two-lab setup
(:mod:`fcev_bringup.dds`, ``docs/two_sites.md``); processes started in a namespace
(:meth:`TwoHosts.start`) get its environment and a log file.

Namespaces, devices and processes are named with a prefix unique to the run and are
removed on every way out (:class:`TwoHosts` is a context manager). Root is needed
(:func:`preflight` says why it cannot run). The FCEV graph on these hosts is
:mod:`fcev_bringup.twohost`.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fcev_common.contract import DIRECTION_NAMES, SITE1_TO_SITE2, SITE2_TO_SITE1, SITES, received_by

from .dds import dds_environment, fastdds_profile
from .errors import FcevBringupError, ParameterError
from .securehosts import SecuredHosts

__all__ = ['SiteHost', 'TwoHostError', 'TwoHosts', 'log_tail', 'preflight']


class TwoHostError(FcevBringupError):
    """The two-host setup cannot be created, or a process of it failed."""


def preflight() -> str | None:
    """Why the two-host harness cannot run here, or ``None`` if it can.

    Returns
    -------
    str or None
        A one-line reason (not root, no ``ip netns``, no ``/dev/net/tun``).
    """
    if os.geteuid() != 0:
        return 'network namespaces and TAP devices need root'
    if shutil.which('ip') is None:
        return 'the ip command (iproute2) is not installed'
    if not os.path.exists('/dev/net/tun'):
        return '/dev/net/tun is missing (no tun/tap support)'
    done = subprocess.run(['ip', 'netns', 'list'], capture_output=True, text=True)
    if done.returncode != 0:
        return f'ip netns is unavailable: {done.stderr.strip()}'
    return None


@dataclass(frozen=True)
class SiteHost:
    """One emulated host.

    Attributes
    ----------
    site : str
        ``site1`` or ``site2``.
    netns : str
        Network namespace name.
    tap : str
        Name of its end of the link (a TAP device).
    address : str
        IPv4 address on the link.
    """

    site: str
    netns: str
    tap: str
    address: str


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    done = subprocess.run(['ip', *args], capture_output=True, text=True)
    if check and done.returncode != 0:
        raise TwoHostError(f'ip {" ".join(args)}: {done.stderr.strip()}')
    return done


@dataclass
class _Proc:
    name: str
    popen: subprocess.Popen
    log: Path
    check: bool = True


class TwoHosts:
    """Two network namespaces joined by a delay line; a context manager.

    Parameters
    ----------
    work_dir : Path
        Directory for the DDS profiles and process logs.
    delay_s : mapping
        One-way delay per direction, ``{"site1_to_site2": s, "site2_to_site1": s}`` [s].
    prefix : str, optional
        Name prefix of the namespaces and devices (default ``fcevt`` + a per-process
        number); at most 9 characters.
    domain_id : int, optional
        ROS domain id of both hosts (default derived from the process id).
    subnet : str
        The first three octets of the /30 (``10.250.0`` gives ``.1`` and ``.2``).
    secure : Path, optional
        Key directory of both sites (``fcev keys``): the hosts are joined by the secured
        link instead (:class:`fcev_bringup.securehosts.SecuredHosts`: WireGuard beneath
        DDS, firewall, profiles on the tunnel addresses, every process started through
        the fail-closed gate); :attr:`secured` is it.
    outsider : bool
        With ``secure``: a third namespace joins the link (see ``SecuredHosts``).

    Notes
    -----
    On entry: the namespaces are created, the delay line started (it creates the TAP
    devices and moves one into each namespace), addresses set, ``lo`` and the link
    brought up, IPv6 switched off on them. On exit, on every path: the processes started
    with :meth:`start` get SIGINT (then SIGKILL after ``stop_timeout_s``), the delay line
    SIGTERM (its devices vanish with it), and the namespaces are deleted.
    """

    def __init__(
        self,
        work_dir: Path,
        delay_s: Mapping[str, float],
        *,
        prefix: str | None = None,
        domain_id: int | None = None,
        subnet: str = '10.250.0',
        stop_timeout_s: float = 20.0,
        secure: Path | None = None,
        outsider: bool = False,
    ) -> None:
        prefix = prefix or f'fcevt{os.getpid() % 10000}'
        if not prefix.isalnum() or len(prefix) > 9:
            raise ParameterError('prefix', prefix, '-', '1 to 9 letters or digits')
        self.delay_s = {d: float(delay_s[d]) for d in DIRECTION_NAMES}
        for d, value in self.delay_s.items():
            if not 0.0 <= value <= 10.0:
                raise ParameterError(f'delay_s.{d}', value, 's', 'a number in [0, 10]')
        self.work_dir = Path(work_dir)
        self.domain_id = int(domain_id if domain_id is not None else 1 + os.getpid() % 100)
        self.hosts = {
            site: SiteHost(site, f'{prefix}_{site}', f'{prefix}{site[-1]}', f'{subnet}.{i + 1}')
            for i, site in enumerate(SITES)
        }
        self.stop_timeout_s = float(stop_timeout_s)
        self.link_stats: dict[str, Any] = {}
        self._procs: list[_Proc] = []
        self._line: subprocess.Popen | None = None
        self._netns: list[str] = []
        self.secure_keys = None if secure is None else Path(secure)
        self.outsider = bool(outsider)
        self.secured: SecuredHosts | None = None

    # -- setup and teardown -----------------------------------------------------
    def __enter__(self) -> TwoHosts:
        try:
            self._setup()
            if self.secure_keys is not None:
                self.secured = SecuredHosts(self, self.secure_keys, outsider=self.outsider)
                self.secured.up()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _setup(self) -> None:
        reason = preflight()
        if reason is not None:
            raise TwoHostError(reason)
        self.work_dir.mkdir(parents=True, exist_ok=True)
        for host in self.hosts.values():
            _ip('netns', 'add', host.netns)
            self._netns.append(host.netns)
        h1, h2 = self.hosts['site1'], self.hosts['site2']
        cmd = [
            sys.executable,
            '-m',
            'fcev_bringup.delayline',
            '--end',
            f'{h1.tap}:{h1.netns}',
            '--end',
            f'{h2.tap}:{h2.netns}',
            '--delay-ms',
            repr(self.delay_s[SITE1_TO_SITE2] * 1e3),
            '--delay-back-ms',
            repr(self.delay_s[SITE2_TO_SITE1] * 1e3),
        ]
        self._line_log = self.work_dir / 'delayline.log'
        self._line = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=self._line_log.open('w'),
            text=True,
            env={**os.environ, 'PYTHONUNBUFFERED': '1'},
        )
        first = self._line.stdout.readline().strip() if self._line.stdout else ''
        if first != 'ready':
            self._line.wait(timeout=10)
            raise TwoHostError(f'delay line did not start: {self._line_log.read_text().strip()}')
        for host in self.hosts.values():
            n = host.netns
            for key in ('all', 'default', 'lo', host.tap):
                _ip(
                    'netns',
                    'exec',
                    n,
                    'sysctl',
                    '-q',
                    '-w',
                    f'net.ipv6.conf.{key}.disable_ipv6=1',
                    check=False,
                )
            _ip('-n', n, 'link', 'set', 'lo', 'up')
            _ip('-n', n, 'addr', 'add', f'{host.address}/30', 'dev', host.tap)
            _ip('-n', n, 'link', 'set', host.tap, 'up')
            profile = self.work_dir / f'fastdds_{host.site}.xml'
            profile.write_text(
                fastdds_profile(host.address, self.hosts[received_by(host.site).sender].address)
            )

    def close(self) -> None:
        """Stop every process, the delay line, and delete the namespaces (idempotent)."""
        try:
            _stop([p.popen for p in self._procs], signal.SIGINT, self.stop_timeout_s)
        finally:
            self._procs.clear()
            if self.secured is not None:
                self.secured.close()
            if self._line is not None:
                _stop([self._line], signal.SIGTERM, 5.0)
                if self._line.stdout is not None:
                    text = self._line.stdout.read()
                    self._line.stdout.close()
                    for line in text.splitlines():
                        if line.startswith('{'):
                            self.link_stats = json.loads(line)
                self._line = None
            for n in self._netns:
                _kill_netns_pids(n)
                _ip('netns', 'delete', n, check=False)
            self._netns.clear()
            if self.secured is not None:
                self.secured.remove_namespaces()

    # -- processes ----------------------------------------------------------------
    def environment(self, site: str, base: Mapping[str, str] | None = None) -> dict[str, str]:
        """DDS environment of a process on host ``site`` (see :func:`dds_environment`)."""
        log_dir = self.work_dir / f'ros_log_{site}'
        return dds_environment(
            os.environ if base is None else base,
            self.work_dir / f'fastdds_{site}.xml',
            self.domain_id,
            log_dir,
        )

    def start(
        self,
        site: str,
        name: str,
        cmd: Sequence[str],
        env: Mapping[str, str] | None = None,
        check: bool = True,
    ) -> subprocess.Popen:
        """Start ``cmd`` in the namespace of ``site``; output goes to ``<work_dir>/<name>.log``.

        ``check=False``: a command that ends by itself (an e-stop call), not watched by
        :meth:`check_running`.
        """
        host = self.hosts[site]
        if self.secured is not None:
            cmd = self.secured.command(site, cmd)
        log = self.work_dir / f'{name}.log'
        with log.open('w') as out:
            popen = subprocess.Popen(
                ['ip', 'netns', 'exec', host.netns, *cmd],
                env=dict(env) if env is not None else self.environment(site),
                stdout=out,
                stderr=subprocess.STDOUT,
            )
        self._procs.append(_Proc(name, popen, log, check))
        return popen

    def check_running(self) -> None:
        """Raise :class:`TwoHostError` if a started process has stopped."""
        for p in self._procs:
            if p.check and p.popen.poll() is not None:
                raise TwoHostError(
                    f'{p.name} stopped early (exit {p.popen.returncode}): {log_tail(p.log)}'
                )
        if self._line is not None and self._line.poll() is not None:
            raise TwoHostError(
                f'delay line stopped (exit {self._line.returncode}): {log_tail(self._line_log)}'
            )

    def cut_link(self) -> None:
        """Cut the link: every packet sent into it from now on is lost, both ways."""
        self._signal_line(signal.SIGUSR1)

    def restore_link(self) -> None:
        """Restore a cut link."""
        self._signal_line(signal.SIGUSR2)

    def _signal_line(self, sig: int) -> None:
        if self._line is None or self._line.poll() is not None:
            raise TwoHostError('the delay line is not running')
        self._line.send_signal(sig)

    def stop_processes(self) -> None:
        """SIGINT the started processes (recorders close their bags) and wait for them."""
        _stop([p.popen for p in self._procs], signal.SIGINT, self.stop_timeout_s)
        self._procs.clear()


def _stop(procs: Sequence[subprocess.Popen], sig: int, timeout_s: float) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(sig)
    deadline = time.monotonic() + timeout_s
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _kill_netns_pids(netns: str) -> None:
    """SIGKILL whatever still runs in a namespace this harness created."""
    done = _ip('netns', 'pids', netns, check=False)
    for pid in done.stdout.split():
        try:
            os.kill(int(pid), signal.SIGKILL)
        except (ProcessLookupError, ValueError):
            pass


def log_tail(path: Path, n: int = 5) -> str:
    """The last ``n`` lines of the log at ``path``, joined by `` | `` (empty if unreadable)."""
    try:
        return ' | '.join(path.read_text().strip().splitlines()[-n:])
    except OSError:
        return ''
