# SPDX-License-Identifier: Apache-2.0
"""Start and stop ROS node processes for the system tests (loaded by path by the tests).

Processes are started as ``ros2 run`` would start them (the executable under
``<package prefix>/lib/<package>/``) with the DDS-isolated environment of the
``ros_env`` fixtures; every process gets its own log file. :class:`Processes` stops
whatever is still running when the test ends, one process at a time by its id.

The fixture :func:`procs` (registered by ``test/conftest.py``) gives a test its
:class:`Processes`. On a loaded machine a node may take tens of seconds to start (numba
kernels, DDS discovery), so the helpers wait for explicit events with generous bounds
rather than sleeping: a log line (:meth:`Processes.wait_for_log`), a probe whose topics
have publishers (:meth:`Processes.probe`), a publisher whose topics have subscribers
(:meth:`Processes.publisher`), any condition (:meth:`Processes.wait_until`).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import pytest
import yaml

HERE = Path(__file__).resolve().parent
PUBLISHER = HERE / 'coupling_publisher.py'
PROBE = HERE / 'topic_probe.py'
NS = 1_000_000_000
#: How long a process may take to start, or an awaited event to happen, on a loaded machine.
START_S = 120.0


def stamp_ns(msg) -> int:
    """``header.stamp`` of a message [ns]."""
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


def assert_running_throughout(data: Mapping[str, list], topics: Sequence[str]) -> None:
    """Every sample of the coupling ``topics`` of a bag (:func:`read_bag`) says
    ``running``: no safe state, no e-stop. The offline engine has neither, so it is a
    reference for such a run only; the message names the steps that were not and the
    largest lateness of a sample's log time after its stamp (an overloaded machine)."""
    from fcev_common.contract import COUPLING_STATUS

    running = COUPLING_STATUS.index('running')
    for topic in topics:
        off = sum(1 for _, m in data[topic] if m.status != running)
        late_s = max((t - stamp_ns(m)) / NS for t, m in data[topic])
        assert not off, (
            f'{topic}: {off} samples not running (safe state or e-stop), the largest '
            f'lateness {late_s:.3f} s: the run is no like-for-like of the engine reference'
        )


def read_bag(bag: Path) -> dict[str, list]:
    """Every message of a bag: ``{topic: [(log_time_ns, message), ...]}`` in log order."""
    from rosbags.highlevel import AnyReader

    from fcev_bringup.bagwriter import fcev_typestore

    data: dict[str, list] = {}
    with AnyReader([bag], default_typestore=fcev_typestore()) as reader:
        for conn, log_time, raw in reader.messages():
            data.setdefault(conn.topic, []).append(
                (log_time, reader.deserialize(raw, conn.msgtype))
            )
    return data


def executable(package: str, name: str) -> str:
    """Path of ``ros2 run package name``."""
    from ament_index_python.packages import get_package_prefix

    path = Path(get_package_prefix(package)) / 'lib' / package / name
    assert path.is_file(), f'{path} missing (make build)'
    return str(path)


def write_params(path: Path, node: str, values: Mapping[str, Any]) -> Path:
    """Parameter file of ``node`` (``ros__parameters`` under ``/<node>``)."""
    path.write_text(yaml.safe_dump({f'/{node}': {'ros__parameters': dict(values)}}))
    return path


def read_lines(path: Path) -> list[dict]:
    """The JSON lines a probe wrote (a torn last line after a kill is skipped)."""
    out = []
    for line in Path(path).read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            pass
    return out


class Processes:
    """The processes of one test; use as a context manager."""

    def __init__(self, env: Mapping[str, str], log_dir: Path) -> None:
        self.env = dict(env)
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.procs: dict[str, subprocess.Popen] = {}
        self.stopped: set[str] = set()

    def start(self, name: str, cmd: Sequence[str]) -> subprocess.Popen:
        with (self.log_dir / f'{name}.log').open('w') as log:
            proc = subprocess.Popen(list(cmd), env=self.env, stdout=log, stderr=subprocess.STDOUT)
        self.procs[name] = proc
        return proc

    def node(
        self,
        name: str,
        package: str,
        exe: str,
        *ros_args: str,
        params: Mapping[str, Any] | None = None,
    ) -> subprocess.Popen:
        """Start ``ros2 run package exe`` with ``ros_args`` and ``-p NAME:=VALUE`` of
        ``params`` (booleans as ``true``/``false``)."""
        return self.start(
            name, [executable(package, exe), '--ros-args', *ros_args, *parameter_args(params)]
        )

    def script(self, name: str, script: Path, *args: str) -> subprocess.Popen:
        return self.start(name, [sys.executable, str(script), *args])

    def probe(
        self, out: Path, *topics: str, name: str = 'probe', timeout_s: float = START_S
    ) -> subprocess.Popen:
        """Start a probe (``topic_probe.py``) of ``topics`` (``TOPIC:PKG/msg/TYPE``) writing
        to ``out``; wait until every topic has a publisher."""
        ready = Path(out).with_name(f'{Path(out).name}.ready')
        proc = self.script(name, PROBE, '--out', str(out), '--ready', str(ready), *topics)
        self.wait_for(ready, timeout_s)
        return proc

    def publisher(
        self, log: Path, *topics: str, name: str = 'publisher', args: Sequence[str] = ()
    ) -> subprocess.Popen:
        """Start a coupling publisher (``coupling_publisher.py``) of ``topics``
        (``TOPIC:TYPE``) logging to ``log``; it sends once every topic has a subscriber."""
        return self.script(
            name, PUBLISHER, '--log', str(log), '--wait-for-subscribers', *args, *topics
        )

    def log(self, name: str) -> str:
        return (self.log_dir / f'{name}.log').read_text()

    def cpu_seconds(self, name: str) -> float:
        """CPU time (user + system) a running process has used so far [s]."""
        fields = Path(f'/proc/{self.procs[name].pid}/stat').read_text().rsplit(')', 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')

    def check_running(self) -> None:
        for name, proc in self.procs.items():
            if name in self.stopped:
                continue
            assert proc.poll() is None, (
                f'{name} stopped (exit {proc.returncode}): {self.log(name)[-2000:]}'
            )

    def wait_until(self, what: str, cond: Callable[[], Any], timeout_s: float = START_S) -> None:
        """Wait until ``cond()`` holds, checking that every process still runs."""
        deadline = time.monotonic() + timeout_s
        while not cond():
            self.check_running()
            assert time.monotonic() < deadline, f'{what} not within {timeout_s:g} s'
            time.sleep(0.05)

    def wait_for(self, path: Path, timeout_s: float = START_S) -> None:
        """Wait until ``path`` exists, checking that every process still runs."""
        self.wait_until(f'{path}', Path(path).exists, timeout_s)

    def wait_for_log(self, name: str, text: str, timeout_s: float = START_S) -> None:
        """Wait until the log of process ``name`` contains ``text``."""
        self.wait_until(f'{text!r} in the log of {name}', lambda: text in self.log(name), timeout_s)

    def stop(self, name: str, sig: int = signal.SIGINT, timeout_s: float = 20.0) -> int:
        proc = self.procs[name]
        self.stopped.add(name)
        if proc.poll() is None:
            proc.send_signal(sig)
        try:
            return proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            raise AssertionError(f'{name} did not stop within {timeout_s} s of signal {sig}')

    def __enter__(self) -> 'Processes':
        return self

    def __exit__(self, *exc) -> None:
        self.stop_all()

    def stop_all(self) -> None:
        """SIGINT every process still running; SIGKILL those not gone 10 s later."""
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + 10.0
        for proc in self.procs.values():
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def parameter_args(params: Mapping[str, Any] | None) -> list[str]:
    """``-p NAME:=VALUE`` arguments of ``params`` (booleans as ``true``/``false``)."""
    out = []
    for name, value in (params or {}).items():
        text = str(value).lower() if isinstance(value, bool) else str(value)
        out += ['-p', f'{name}:={text}']
    return out


@pytest.fixture
def procs(tmp_path, ros_env):
    """The test's :class:`Processes` (logs in ``tmp_path/logs``), all stopped at the end."""
    with Processes(ros_env, tmp_path / 'logs') as processes:
        yield processes
