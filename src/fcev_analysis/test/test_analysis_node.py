# SPDX-License-Identifier: Apache-2.0
"""Analysis node over DDS: service, summary topic and exit codes of the real executable."""

from __future__ import annotations

import csv
import math
import signal
import subprocess
import time
from pathlib import Path

import pytest

RUNS = ('d0_none', 'd250_none', 'd250_sliding_l1')
WINDOW = '[5.0, 35.0]'


def _executable() -> str:
    """The node executable as ``ros2 run fcev_analysis analysis`` resolves it."""
    from ament_index_python.packages import get_package_prefix

    path = Path(get_package_prefix('fcev_analysis')) / 'lib' / 'fcev_analysis' / 'analysis'
    assert path.is_file(), f'{path} missing: run make build'
    return str(path)


def _start(env, *params: str, params_file: Path | None = None) -> subprocess.Popen:
    args = [_executable(), '--ros-args']
    if params_file is not None:
        args += ['--params-file', str(params_file)]
    for p in params:
        args += ['-p', p]
    return subprocess.Popen(
        args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def _wait(proc: subprocess.Popen, timeout_s: float) -> str:
    """Wait for the node to exit and return its stderr; kill it if it does not."""
    try:
        return proc.communicate(timeout=timeout_s)[1]
    except subprocess.TimeoutExpired:
        proc.kill()
        err = proc.communicate()[1]
        pytest.fail(f'analysis node still running after {timeout_s:g} s; stderr:\n{err}')


def _csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline='') as fobj:
        return list(csv.DictReader(fobj))


@pytest.fixture(scope='module')
def small_results(bag_tools, tmp_path_factory):
    """Three engine runs (0 ms, 250 ms without and with the sliding observer), 40 s at 0.1 s."""
    return bag_tools.engine_results(
        tmp_path_factory.mktemp('node') / 'results', bag_tools.experiment(run_ids=RUNS)
    )


class _Probe:
    """Client, subscriptions and executor in a context of the test's own."""

    def __init__(self, domain_id: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = Node('analysis_probe', context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)

    def subscribe(self) -> list:
        from fcev_analysis.analysis_node import SUMMARY_QOS, SUMMARY_TOPIC
        from fcev_msgs.msg import AnalysisSummary

        got: list = []
        self.node.create_subscription(AnalysisSummary, SUMMARY_TOPIC, got.append, SUMMARY_QOS)
        return got

    def call(self, client, directory: str):
        from fcev_msgs.srv import Analyze

        future = client.call_async(Analyze.Request(directory=directory))
        # generous: the report takes 10-30 s on a loaded 2-core machine
        self.executor.spin_until_future_complete(future, timeout_sec=180.0)
        assert future.done(), f'no reply for {directory}'
        return future.result()

    def spin_until(self, cond, timeout_s: float = 10.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not cond() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def test_service_and_summary(small_results, tmp_path, ros_env):
    from fcev_analysis.analysis_node import SERVICE
    from fcev_msgs.srv import Analyze

    proc = _start(ros_env, f'window_s:={WINDOW}')
    probe = _Probe(int(ros_env['ROS_DOMAIN_ID']))
    try:
        got = probe.subscribe()
        client = probe.node.create_client(Analyze, SERVICE)
        assert client.wait_for_service(timeout_sec=20.0), proc.poll()
        reply = probe.call(client, str(small_results))
        assert reply.success, reply.message
        report = small_results / 'report'
        assert reply.report == str(report / 'report.html')
        assert Path(reply.report).stat().st_size > 10_000
        assert 'analysed 3 runs' in reply.message
        probe.spin_until(lambda: got)
        assert len(got) == 1
        summary = got[0]
        assert summary.directory == str(small_results)
        assert summary.report == reply.report
        assert summary.header.stamp.sec > 0

        # Energy rows equal the report's energy table.
        energy = _csv(report / 'energy.csv')
        assert [e.run_id for e in summary.energy] == [r['run_id'] for r in energy] == list(RUNS)
        for msg, row in zip(summary.energy, energy, strict=True):
            for field, column in (
                ('hydrogen', 'hydrogen_g'),
                ('fuel_cell_energy', 'fuel_cell_energy_kj'),
                ('battery_energy', 'battery_energy_kj'),
                ('source_energy', 'source_energy_kj'),
                ('final_soc', 'final_soc'),
                ('distance', 'distance_m'),
            ):
                assert math.isclose(
                    getattr(msg, field), float(row[column]), rel_tol=0, abs_tol=1e-9
                ), (msg.run_id, field)
            assert math.isclose(
                msg.source_energy, msg.fuel_cell_energy + msg.battery_energy, rel_tol=1e-12
            )
            assert msg.hydrogen > 0 and 0 < msg.distance < 40.0 * 15.0  # 40 s below 15 m/s
        # Indicator rows equal the long-form indicator table: delayed runs x four signals.
        indicators = _csv(report / 'indicators.csv')
        assert len(summary.indicators) == len(indicators) == 2 * 4
        for msg, row in zip(summary.indicators, indicators, strict=True):
            assert (msg.run_id, msg.signal) == (row['run_id'], row['signal'])
            assert math.isclose(msg.p, float(row['p']), rel_tol=0, abs_tol=1e-9)
            assert math.isclose(msg.p_n, float(row['p_n']), rel_tol=0, abs_tol=1e-9)
        plain = [m for m in summary.indicators if m.run_id == 'd250_none']
        assert {m.signal for m in plain} == {
            'vehicle_speed',
            'fuel_cell_power',
            'battery_power',
            'motor_torque',
        }
        assert all(m.p_n == 1.0 and m.p > 0 for m in plain)

        # A bad directory: success false, the message names it, no new summary.
        missing = tmp_path / 'no_such_results'
        bad = probe.call(client, str(missing))
        assert not bad.success
        assert str(missing) in bad.message
        assert '\n' not in bad.message
        assert bad.report == ''

        # A subscriber that joins late still gets the last (good) summary.
        late = probe.subscribe()
        probe.spin_until(lambda: late)
        assert len(late) == 1
        assert late[0].directory == str(small_results)
        assert len(got) == 1
    finally:
        probe.close()
        proc.send_signal(signal.SIGINT)
        err = _wait(proc, 20.0)
    assert proc.returncode == 0, err


def test_bad_directory_at_start_exits_2(tmp_path, ros_env):
    """With the installed parameter file: an analysis error at start is logged, exit code 2."""
    from ament_index_python.packages import get_package_share_directory

    yaml_file = Path(get_package_share_directory('fcev_analysis')) / 'config' / 'analysis.yaml'
    missing = tmp_path / 'no_such_results'
    proc = _start(
        ros_env, f'directory:={missing}', 'shutdown_after_analysis:=true', params_file=yaml_file
    )
    err = _wait(proc, 30.0)
    assert proc.returncode == 2, err
    assert f'analysis of {missing} failed' in err


def test_directory_at_start_then_shutdown(small_results, tmp_path, ros_env):
    """Start-up analysis with shutdown: exit code 0 and the report written to the directory."""
    report = small_results / 'report' / 'report.html'
    before = report.stat().st_mtime_ns if report.exists() else 0
    proc = _start(
        ros_env,
        f'directory:={small_results}',
        f'window_s:={WINDOW}',
        'shutdown_after_analysis:=true',
    )
    err = _wait(proc, 60.0)
    assert proc.returncode == 0, err
    assert report.stat().st_mtime_ns > before
    assert 'analysed 3 runs' in err


def test_bad_window_is_a_start_error(ros_env):
    proc = _start(ros_env, 'window_s:=[100.0, 20.0]')
    err = _wait(proc, 30.0)
    assert proc.returncode == 2
    assert 'parameter window_s' in err and '0 <= start < stop' in err


def test_launch_description():
    """Where ROS 2 launch is installed, the launch file starts this executable with the YAML."""
    pytest.importorskip('launch_ros')
    import importlib.util

    from ament_index_python.packages import get_package_share_directory

    share = Path(get_package_share_directory('fcev_analysis'))
    spec = importlib.util.spec_from_file_location(
        'analysis_launch', share / 'launch' / 'analysis.launch.py'
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    desc = module.generate_launch_description()
    nodes = [e for e in desc.entities if type(e).__name__ == 'Node']
    assert len(nodes) == 1
    assert nodes[0].node_executable == 'analysis'
    assert (share / 'config' / 'analysis.yaml').is_file()
