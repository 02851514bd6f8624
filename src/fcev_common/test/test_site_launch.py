# SPDX-License-Identifier: Apache-2.0
"""Launch of one site on its own host: the site and its observer read the other site's samples."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_share_directory

from fcev_common.contract import relative, site_topics
from fcev_common.site_launch import LAUNCH_ARGUMENTS, Arg, site_nodes

SITES = ('site1', 'site2')


@pytest.mark.parametrize('site', SITES)
def test_site_and_observer_take_the_remote_samples_as_they_arrive(site):
    site_node, observer = site_nodes(site)
    remote = 'site2' if site == 'site1' else 'site1'
    expected = [(f'{site}/coupling/in', f'{remote}/coupling/out')]  # relative: namespaced
    assert site_node['remappings'] == expected
    assert observer['remappings'] == expected


@pytest.mark.parametrize('site', SITES)
def test_the_site_model_consumes_its_observers_estimate(site):
    site_node, observer = site_nodes(site)
    assert site_node['package'] == f'fcev_{site}'
    assert (site_node['executable'], site_node['name']) == (site, site)
    assert site_node['parameters'][0] == Arg('params_file')
    assert site_node['parameters'][1]['input_topic'] == relative(site_topics(site).estimate)
    assert (observer['executable'], observer['name']) == ('observer', f'observer_{site}')
    assert Path(observer['parameters'][0]).is_file()


@pytest.mark.parametrize('site', SITES)
def test_every_argument_a_node_reads_is_declared(site):
    declared = {'params_file', *(name for name, _, _ in LAUNCH_ARGUMENTS)}
    used = set()
    for node in site_nodes(site):
        for entry in node['parameters']:
            values = entry.values() if isinstance(entry, dict) else [entry]
            used |= {v.name for v in values if isinstance(v, Arg)}
    assert used == declared


def test_an_unknown_site_is_refused_by_name():
    with pytest.raises(ValueError, match="site = 'site3': must be one of site1, site2"):
        site_nodes('site3')


@pytest.mark.parametrize('site', SITES)
def test_the_installed_launch_file_starts_the_site_and_its_observer(site):
    """Where ROS 2 launch is installed, the package's launch file builds both nodes."""
    pytest.importorskip('launch_ros')
    share = Path(get_package_share_directory(f'fcev_{site}'))
    path = share / 'launch' / f'{site}.launch.py'
    spec = importlib.util.spec_from_file_location(f'{site}_launch', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    entities = module.generate_launch_description().entities
    nodes = [e for e in entities if type(e).__name__ == 'Node']
    assert [n.node_executable for n in nodes] == [site, 'observer']
    assert len(entities) - len(nodes) == 1 + len(LAUNCH_ARGUMENTS)
