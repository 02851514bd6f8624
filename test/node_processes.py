# SPDX-License-Identifier: Apache-2.0
"""Start and stop ROS node processes for the system tests (loaded by path by the tests).

Processes are started as ``ros2 run`` would start them (the executable under
``<package prefix>/lib/<package>/``) with the DDS-isolated environment of the
``ros_env`` fixtures; every process gets its own log file. :class:`Processes` stops
whatever is still running when the test ends, one process at a time by its id.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

HERE = Path(__file__).resolve().parent
PUBLISHER = HERE / 'coupling_publisher.py'
PROBE = HERE / 'topic_probe.py'
NS = 1_000_000_000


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

    def node(self, name: str, package: str, exe: str, *ros_args: str) -> subprocess.Popen:
        return self.start(name, [executable(package, exe), '--ros-args', *ros_args])

    def script(self, name: str, script: Path, *args: str) -> subprocess.Popen:
        return self.start(name, [sys.executable, str(script), *args])

    def log(self, name: str) -> str:
        return (self.log_dir / f'{name}.log').read_text()

    def cpu_seconds(self, name: str) -> float:
        """CPU time (user + system) a running process has used so far [s]."""
        import os

        fields = Path(f'/proc/{self.procs[name].pid}/stat').read_text().rsplit(')', 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')

    def check_running(self) -> None:
        for name, proc in self.procs.items():
            if name in self.stopped:
                continue
            assert proc.poll() is None, (
                f'{name} stopped (exit {proc.returncode}): {self.log(name)[-2000:]}'
            )

    def wait_for(self, path: Path, timeout_s: float) -> None:
        """Wait until ``path`` exists, checking that every process still runs."""
        deadline = time.monotonic() + timeout_s
        while not Path(path).exists():
            self.check_running()
            assert time.monotonic() < deadline, f'{path} did not appear within {timeout_s} s'
            time.sleep(0.05)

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
