# SPDX-License-Identifier: Apache-2.0
"""The minimal rig driver of docs/rigs.md runs against a site: extracted from the page as it
stands, started as its own process next to site 1 (fuel cell as a rig, paced on the wall
clock), it is matched, its measurements pass every check and the site's bus uses them.
A driver that publishes best effort and volatile is received once the site's measurement
subscription is overridden (``qos_overrides./site1/fuel_cell/state.subscription.
reliability: best_effort``), and not without.
"""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

pytestmark = pytest.mark.realtime(51)

_spec = importlib.util.spec_from_file_location(
    'rig_harness', Path(__file__).with_name('rig_harness.py')
)
harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(harness)

DOC = Path(__file__).resolve().parents[1] / 'docs' / 'rigs.md'


def driver_source() -> str:
    """The Python block between the driver markers of docs/rigs.md."""
    text = DOC.read_text()
    match = re.search(
        r'<!-- driver:begin -->\s*```python\n(.*?)```\s*<!-- driver:end -->', text, re.S
    )
    assert match, f'{DOC}: no driver block between the markers'
    return match.group(1)


PUBLISHER = "self.create_publisher(FuelCellState, '/site1/fuel_cell/state', 10)"
BEST_EFFORT = (
    "self.create_publisher(FuelCellState, '/site1/fuel_cell/state', rclpy.qos.QoSProfile("
    'depth=10, reliability=rclpy.qos.ReliabilityPolicy.BEST_EFFORT, '
    'durability=rclpy.qos.DurabilityPolicy.VOLATILE))'
)
OVERRIDE = {'qos_overrides./site1/fuel_cell/state.subscription.reliability': 'best_effort'}


def _start(tmp_path_factory, ros_env_factory, best_effort: bool, override: bool):
    tmp = tmp_path_factory.mktemp('rig_driver')
    script = tmp / 'driver.py'
    source = driver_source()
    assert PUBLISHER in source
    script.write_text(source.replace(PUBLISHER, BEST_EFFORT) if best_effort else source)
    params = harness.site_parameters(
        'fuel_cell', cycle_start_s=589.0, **(OVERRIDE if override else {})
    )

    def done(lines):
        # 400 steps run: the site's bus power, or (when the probe does not match the
        # site's publisher) the rig status counting them
        if sum(x['topic'] == '/site1/battery/power' for x in lines) > 400:
            return True
        statuses = list(harness.rig_statuses(lines, 'fuel_cell'))
        return bool(statuses) and int(statuses[-1][1].get('accepted', 0)) > 400

    return harness.run_site_with_rig(
        tmp,
        ros_env_factory(tmp / 'log'),
        'fuel_cell',
        params,
        [str(script)],
        ['/site1/battery/power:fcev_msgs/msg/BatteryPower'],
        done,
    )


@pytest.fixture(scope='module')
def run(tmp_path_factory, ros_env_factory):
    """The driver as the page has it (rclpy's default QoS: reliable, volatile)."""
    return _start(tmp_path_factory, ros_env_factory, best_effort=False, override=False)


@pytest.fixture(scope='module')
def best_effort_runs(tmp_path_factory, ros_env_factory):
    """The driver publishing best effort, with and without the site's QoS override."""
    return {
        override: _start(tmp_path_factory, ros_env_factory, best_effort=True, override=override)
        for override in (True, False)
    }


def test_the_doc_block_is_a_driver_of_the_contract_topics():
    source = driver_source()
    assert "'/site1/fuel_cell/command'" in source and "'/site1/fuel_cell/state'" in source
    compile(source, str(DOC), 'exec')


def test_the_docs_driver_feeds_the_site_with_valid_measurements(run):
    statuses = list(harness.rig_statuses(run, 'fuel_cell'))
    assert statuses, 'no rig status on /diagnostics'
    level, last = statuses[-1]
    assert last['state'] == 'up' and int(last['accepted']) > 300
    assert int(last['nonfinite']) == 0 and int(last['out_of_range']) == 0
    # on a loaded machine a sample may arrive later than rig.max_age_s (WARN): rarely
    assert int(last['stale']) <= 0.01 * int(last['received'])
    assert level == (1 if int(last['stale']) else 0)


def test_the_site_bus_runs_on_the_benchs_power(run):
    # no site 2: the request is 0, so the battery absorbs what the bench delivers
    used = [-x['msg']['power'] for x in run if x['topic'] == '/site1/battery/power']
    assert len(used) > 400
    assert sum(250.0 < p < 400.0 for p in used[50:]) > 0.95 * len(used[50:])


@pytest.mark.parametrize('override', [True, False], ids=['with-override', 'without'])
def test_a_best_effort_driver_is_received_once_the_subscription_is_overridden(
    best_effort_runs, override
):
    _, last = list(harness.rig_statuses(best_effort_runs[override], 'fuel_cell'))[-1]
    if override:
        assert last['state'] == 'up' and int(last['accepted']) > 300
    else:  # a reliable subscription does not match a best-effort publisher
        assert last['state'] == 'down' and int(last['received']) == 0
