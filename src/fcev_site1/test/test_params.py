# SPDX-License-Identifier: Apache-2.0
"""Parameter sets, presets, parameter files and validation errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from fcev_site1.errors import ConfigFileError, ParameterError, UnknownParameterError
from fcev_site1.fuel_cell import FuelCellParams
from fcev_site1.site import PRESETS, Site1Params, load_site1_params, site1_parameter_file

CONFIG = Path(__file__).resolve().parents[1] / 'config'


def test_default_preset_is_dataclass_defaults():
    assert load_site1_params() == Site1Params()
    assert Site1Params().driver.motor_peak_power_w == 25000.0


def test_paper_literal_preset_changes_only_motor_envelope():
    p = load_site1_params(preset='paper_literal')
    assert p.driver.motor_peak_power_w == 2500.0
    changed = {k for k, v in p.to_flat().items() if Site1Params().to_flat()[k] != v}
    assert changed == {'driver.motor_peak_power_w'}


@pytest.mark.parametrize(
    ('preset', 'name'), [('default', 'site1.yaml'), ('paper_literal', 'site1_paper_literal.yaml')]
)
def test_shipped_files_equal_presets(preset, name):
    assert load_site1_params(CONFIG / name) == load_site1_params(preset=preset)
    # the shipped file is what the generator writes (no drift between code and file)
    body = [ln for ln in (CONFIG / name).read_text().splitlines() if not ln.startswith('#')]
    gen = [ln for ln in site1_parameter_file(load_site1_params(preset=preset)).splitlines()]
    assert body == gen


def test_file_nested_and_dotted_keys(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text(
        'site1:\n  ros__parameters:\n    use_sim_time: true\n'
        '    fuel_cell:\n      n_cells: 30\n    battery.initial_soc: 0.8\n'
    )
    p = load_site1_params(
        f, overrides={'ecu': {'soc_target': 0.7}, 'ambient_temperature_k': 283.15}
    )
    assert p.fuel_cell.n_cells == 30
    assert p.battery.initial_soc == 0.8
    assert p.ecu.soc_target == 0.7
    assert p.ambient_temperature_k == 283.15


def test_wildcard_node_section(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text('/**:\n  ros__parameters:\n    fuel_cell.purge_fraction: 0.05\n')
    assert load_site1_params(f).fuel_cell.purge_fraction == 0.05


def test_error_message_names_parameter_unit_and_range():
    with pytest.raises(ParameterError) as info:
        load_site1_params(overrides={'fuel_cell.n_cells': -3})
    assert str(info.value) == 'fuel_cell.n_cells = -3: must be an integer in [1, 1000] [-]'
    assert (info.value.name, info.value.unit) == ('fuel_cell.n_cells', '-')


@pytest.mark.parametrize(
    ('override', 'message'),
    [
        (
            {'fuel_cell.n_cells': 21},
            'fuel_cell.n_cells = 21: must be an integer in [22, 1000] '
            '(to reach fuel_cell.peak_power_w = 6500 W) [-]',
        ),
        (
            {'fuel_cell.min_power_w': 7000.0},
            'fuel_cell.min_power_w = 7000.0: must be a number in '
            '[0, 6000) (below fuel_cell.rated_power_w) [W]',
        ),
    ],
    ids=['cells_for_peak_power', 'min_below_rated_power'],
)
def test_limits_that_depend_on_another_parameter_name_it(override, message):
    """Each declared range alone is checked in test/test_site_parameters.py."""
    with pytest.raises(ParameterError) as info:
        load_site1_params(overrides=override)
    assert str(info.value) == message


def test_unknown_key_in_overrides_and_file(tmp_path):
    with pytest.raises(
        UnknownParameterError,
        match=(
            r'fuel_cell.n_cell: unknown site-1 parameter in overrides '
            r'\(did you mean fuel_cell.n_cells\?\)'
        ),
    ):
        load_site1_params(overrides={'fuel_cell': {'n_cell': 20}})
    f = tmp_path / 'p.yaml'
    f.write_text('site1:\n  ros__parameters:\n    motor:\n      x: 1\n')
    with pytest.raises(UnknownParameterError, match=f'motor.x: unknown site-1 parameter in {f}'):
        load_site1_params(f)


def test_bad_files(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text('site2:\n  ros__parameters: {}\n')
    with pytest.raises(ConfigFileError, match="no 'site1' section"):
        load_site1_params(f)
    f.write_text('site1: [1, 2\n')
    with pytest.raises(ConfigFileError, match='not valid YAML'):
        load_site1_params(f)
    with pytest.raises(ConfigFileError, match='cannot read'):
        load_site1_params(tmp_path / 'none.yaml')


def test_unknown_preset():
    with pytest.raises(
        ParameterError, match="preset = 'fast': must be one of 'default', 'paper_literal'"
    ):
        load_site1_params(preset='fast')
    assert set(PRESETS) == {'default', 'paper_literal'}


def test_direct_dataclass_validation():
    with pytest.raises(ParameterError, match=r'fuel_cell.double_layer_capacitance_f = 0.0'):
        FuelCellParams(double_layer_capacitance_f=0.0)
