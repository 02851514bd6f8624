# SPDX-License-Identifier: Apache-2.0
"""User-space delay line: an Ethernet link between two TAP devices with a one-way delay.

Each end of the link is a TAP device (``IFF_TAP | IFF_NO_PI``) opened by this process;
:func:`open_tap` creates it and :func:`move_to_netns` moves its interface into a network
namespace, so the two namespaces see an ordinary point-to-point Ethernet link. A
:class:`DelayLine` reads every frame that one end sends and writes it to the other end
``delay_ns`` later (per direction), keeping the order of the frames. It emulates what
``tc qdisc ... netem delay`` does on kernels without the netem qdisc, at the level of
packets, so everything that crosses the link — DDS discovery, data, heartbeats and
acknowledgements, ARP — sees the delay.

Timing uses the integer-nanosecond monotonic clock. Frames wait in a FIFO per direction
(a constant delay keeps the arrival order, so the head of the FIFO is always the next
frame due); the loop sleeps in ``epoll`` until the next frame is due or a frame
arrives, and never spins. ``epoll`` has a millisecond timeout, so a frame leaves up to
about 1 ms after its due time plus scheduling latency; :attr:`DelayLine.stats` reports
the lateness seen.

The TAP devices are not persistent: they disappear when this process closes them or
exits, whatever namespace they are in.

Run as a program (root only)::

    python -m fcev_bringup.delayline --end fcevt1a:ns1 --end fcevt1b:ns2 \
        --delay-ms 250 [--delay-back-ms 250]

It prints ``ready`` once both devices are in their namespaces, relays until SIGINT or
SIGTERM, and prints one line of JSON statistics at exit. SIGUSR1 cuts the link (every
frame sent into it is lost, both directions; frames already on the way still arrive,
as on a real path), SIGUSR2 restores it.
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import select
import signal
import struct
import subprocess
import sys
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

from .errors import FcevBringupError, ParameterError

__all__ = ['DelayLine', 'DelayLineError', 'DirectionStats', 'main', 'move_to_netns', 'open_tap']

_TUNSETIFF = 0x400454CA
_IFF_TAP = 0x0002
_IFF_NO_PI = 0x1000
_IFNAMSIZ = 16
_FRAME_MAX = 65536
_NS_PER_MS = 1_000_000


class DelayLineError(FcevBringupError):
    """A TAP device that cannot be created or moved, or a link that fails."""


def open_tap(name: str) -> int:
    """Create the TAP device ``name`` and return its file descriptor (non-blocking).

    Parameters
    ----------
    name : str
        Interface name, at most 15 characters.

    Returns
    -------
    int
        File descriptor; closing it removes the device.
    """
    if not name or len(name) >= _IFNAMSIZ or '/' in name or ' ' in name:
        raise ParameterError(
            'tap name', name, '-', f'an interface name of 1 to {_IFNAMSIZ - 1} characters'
        )
    try:
        fd = os.open('/dev/net/tun', os.O_RDWR | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise DelayLineError(
            f'cannot open /dev/net/tun ({exc.strerror}): root and the tun module are needed'
        ) from None
    try:
        fcntl.ioctl(fd, _TUNSETIFF, struct.pack('16sH', name.encode(), _IFF_TAP | _IFF_NO_PI))
    except OSError as exc:
        os.close(fd)
        raise DelayLineError(f'cannot create TAP device {name!r}: {exc.strerror}') from None
    return fd


def move_to_netns(name: str, netns: str) -> None:
    """Move interface ``name`` into the network namespace ``netns`` (``ip link set``)."""
    done = subprocess.run(
        ['ip', 'link', 'set', 'dev', name, 'netns', netns], capture_output=True, text=True
    )
    if done.returncode != 0:
        raise DelayLineError(f'cannot move {name} into netns {netns}: {done.stderr.strip()}')


@dataclass
class DirectionStats:
    """Counters of one direction of the link.

    Attributes
    ----------
    frames, bytes : int
        Frames and bytes delivered [-], [B].
    dropped : int
        Frames the receiving device refused (queue full) [-].
    cut : int
        Frames lost because the link was cut [-].
    late_max_ns : int
        Largest delivery time minus due time [ns].
    late_sum_ns : int
        Sum of delivery time minus due time over the frames [ns].
    """

    frames: int = 0
    bytes: int = 0
    dropped: int = 0
    cut: int = 0
    late_max_ns: int = 0
    late_sum_ns: int = 0

    def as_dict(self) -> dict[str, float]:
        mean = self.late_sum_ns / self.frames if self.frames else 0.0
        return {
            'frames': self.frames,
            'bytes': self.bytes,
            'dropped': self.dropped,
            'cut': self.cut,
            'late_mean_ms': mean / _NS_PER_MS,
            'late_max_ms': self.late_max_ns / _NS_PER_MS,
        }


@dataclass
class _Direction:
    src: int
    dst: int
    delay_ns: int
    queue: deque = field(default_factory=deque)
    stats: DirectionStats = field(default_factory=DirectionStats)


class DelayLine:
    """Relay frames between two TAP descriptors, each direction with its own delay.

    Parameters
    ----------
    fd_a, fd_b : int
        Non-blocking TAP file descriptors of the two ends.
    delay_ab_ns, delay_ba_ns : int
        One-way delay from end a to end b and from b to a [ns], >= 0.
    max_queued : int
        Frames held per direction at most; further frames are dropped and counted.
    """

    def __init__(
        self, fd_a: int, fd_b: int, delay_ab_ns: int, delay_ba_ns: int, *, max_queued: int = 100_000
    ) -> None:
        for name, value in (('delay_ab_ns', delay_ab_ns), ('delay_ba_ns', delay_ba_ns)):
            if not isinstance(value, int) or not 0 <= value <= 3600 * 10**9:
                raise ParameterError(name, value, 'ns', 'an integer in [0, 3.6e12]')
        self._dirs = {
            fd_a: _Direction(fd_a, fd_b, delay_ab_ns),
            fd_b: _Direction(fd_b, fd_a, delay_ba_ns),
        }
        self._max_queued = int(max_queued)
        self.overflow = 0
        #: While True every frame sent into the link is lost (:meth:`run`: SIGUSR1/SIGUSR2).
        self.cut = False
        self.cuts: list[tuple[int, int]] = []

    @property
    def stats(self) -> dict[str, dict[str, float]]:
        """Statistics per direction (``a_to_b``, ``b_to_a``)."""
        a, b = self._dirs.values()
        return {'a_to_b': a.stats.as_dict(), 'b_to_a': b.stats.as_dict()}

    def run(self, stop_fd: int) -> None:
        """Relay until ``stop_fd`` delivers a byte other than SIGUSR1/SIGUSR2.

        ``stop_fd`` is the read end of the signal wake-up pipe
        (:func:`signal.set_wakeup_fd`): each byte is a signal number. SIGUSR1 cuts the
        link, SIGUSR2 restores it; the times are kept in :attr:`cuts` (monotonic ns).
        """
        ep = select.epoll()
        try:
            for fd in self._dirs:
                ep.register(fd, select.EPOLLIN)
            ep.register(stop_fd, select.EPOLLIN)
            while True:
                now = time.monotonic_ns()
                self._deliver(now)
                due = min((d.queue[0][0] for d in self._dirs.values() if d.queue), default=None)
                timeout = -1.0 if due is None else max(0.0, (due - now) / 1e9)
                events = ep.poll(timeout)
                for fd, _ in events:
                    if fd == stop_fd:
                        if not self._control(os.read(stop_fd, 64)):
                            return
                        continue
                    self._read(self._dirs[fd])
        finally:
            ep.close()

    def _control(self, signals: bytes) -> bool:
        """Apply the signals received; False when one of them asks to stop."""
        for signum in signals:
            if signum == signal.SIGUSR1 and not self.cut:
                self.cut = True
                self.cuts.append((time.monotonic_ns(), -1))
            elif signum == signal.SIGUSR2 and self.cut:
                self.cut = False
                self.cuts[-1] = (self.cuts[-1][0], time.monotonic_ns())
            elif signum not in (signal.SIGUSR1, signal.SIGUSR2):
                return False
        return True

    def _read(self, d: _Direction) -> None:
        while True:
            try:
                frame = os.read(d.src, _FRAME_MAX)
            except BlockingIOError:
                return
            if not frame:
                return
            if self.cut:
                d.stats.cut += 1
                continue
            if len(d.queue) >= self._max_queued:
                self.overflow += 1
                continue
            d.queue.append((time.monotonic_ns() + d.delay_ns, frame))

    def _deliver(self, now: int) -> None:
        for d in self._dirs.values():
            q = d.queue
            while q and q[0][0] <= now:
                due, frame = q.popleft()
                try:
                    os.write(d.dst, frame)
                except (BlockingIOError, OSError):
                    d.stats.dropped += 1
                    continue
                late = time.monotonic_ns() - due
                s = d.stats
                s.frames += 1
                s.bytes += len(frame)
                s.late_sum_ns += late
                s.late_max_ns = max(s.late_max_ns, late)


def _end(text: str) -> tuple[str, str]:
    name, sep, netns = text.partition(':')
    if not sep or not name or not netns:
        raise ParameterError('--end', text, '-', 'TAP:NETNS, e.g. fcevt1a:fcevt_ns1')
    return name, netns


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: create the two ends, relay until SIGINT/SIGTERM, print statistics."""
    parser = argparse.ArgumentParser(
        prog='python -m fcev_bringup.delayline', description=__doc__.split('\n\n')[0]
    )
    parser.add_argument(
        '--end',
        action='append',
        required=True,
        type=_end,
        metavar='TAP:NETNS',
        help='a TAP device to create and the namespace to move it into (twice: a, then b)',
    )
    for flag, way in (('--delay-ms', 'a -> b'), ('--delay-back-ms', 'b -> a')):
        back = flag == '--delay-back-ms'
        parser.add_argument(
            flag,
            type=float,
            required=not back,
            help=f'one-way delay {way} [ms]' + (' (default: --delay-ms)' if back else ''),
        )
    try:
        args = parser.parse_args(argv)
        if len(args.end) != 2:
            raise ParameterError(
                '--end', [f'{n}:{s}' for n, s in args.end], '-', 'given exactly twice'
            )
        back = args.delay_ms if args.delay_back_ms is None else args.delay_back_ms
        delays = []
        for name, value in (('--delay-ms', args.delay_ms), ('--delay-back-ms', back)):
            if not 0.0 <= value <= 3.6e6:
                raise ParameterError(name, value, 'ms', 'a number in [0, 3.6e6]')
            delays.append(round(value * _NS_PER_MS))
        fds = []
        try:
            for name, _ in args.end:
                fds.append(open_tap(name))
            for name, netns in args.end:
                move_to_netns(name, netns)
            stop_r, stop_w = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
            signal.set_wakeup_fd(stop_w)
            for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1, signal.SIGUSR2):
                signal.signal(sig, lambda *_: None)
            line = DelayLine(fds[0], fds[1], delays[0], delays[1])
            print('ready', flush=True)
            line.run(stop_r)
            print(
                json.dumps(
                    {
                        **line.stats,
                        'overflow': line.overflow,
                        'cuts_ns': [list(c) for c in line.cuts],
                    }
                ),
                flush=True,
            )
        finally:
            for fd in fds:
                os.close(fd)
    except FcevBringupError as exc:
        print(f'delayline: error: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
