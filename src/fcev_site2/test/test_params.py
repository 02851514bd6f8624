# SPDX-License-Identifier: Apache-2.0
"""Parameter file, presets and validation."""

from __future__ import annotations

import dataclasses
import re

import pytest
import yaml
from numpy.testing import assert_allclose

from fcev_site2.errors import ConfigFileError, ParameterError, UnknownParameterError
from fcev_site2.params import (
    PARAMETER_NAMES,
    PRESETS,
    MotorParams,
    Site2Params,
    VehicleParams,
    default_config_path,
    load_site2_params,
)
from fcev_site2.site import NS2


def _write(tmp_path, params):
    path = tmp_path / 'site2.yaml'
    path.write_text(yaml.safe_dump({'site2': {'ros__parameters': params}}))
    return path


def test_config_file_is_the_default_preset_and_lists_every_parameter():
    doc = yaml.safe_load(default_config_path().read_text())
    assert set(doc['site2']['ros__parameters']) == set(PARAMETER_NAMES)
    assert load_site2_params(default_config_path()) == load_site2_params() == Site2Params()
    assert Site2Params().to_flat() == doc['site2']['ros__parameters']


def test_spec_values_of_the_vehicle():
    v = load_site2_params().vehicle
    assert (v.mass_kg, v.transmission_ratio, v.transmission_efficiency, v.tyre_radius_m) == (
        1600,
        1,
        0.92,
        0.3,
    )
    assert (v.rolling_resistance, v.drag_coefficient, v.frontal_area_m2) == (0.01, 0.35, 2.8)
    assert (v.air_density_kg_m3, v.rotational_mass_factor, v.gravity_m_s2, v.road_grade_rad) == (
        1.2,
        1.05,
        9.81,
        0,
    )


def test_presets():
    lit = load_site2_params(preset='paper_literal')
    assert (lit.motor.rated_power_w, lit.motor.peak_power_w, lit.preset) == (
        800.0,
        2500.0,
        'paper_literal',
    )
    assert lit.vehicle == VehicleParams()
    d = load_site2_params(preset='default').motor
    assert (d.n_motors, d.rated_power_w, d.peak_power_w) == (4, 8000.0, 25000.0)
    assert_allclose(d.max_torque_nm, 25000.0 / 80.0)
    assert set(PRESETS) == {'default', 'paper_literal'}


def test_precedence_preset_then_file_then_overrides(tmp_path):
    path = _write(
        tmp_path,
        {'vehicle': {'mass_kg': 1500.0}, 'motor.rated_power_w': 700.0, 'use_sim_time': True},
    )
    p = load_site2_params(path, preset='paper_literal')
    assert (p.preset, p.vehicle.mass_kg) == ('paper_literal', 1500.0)
    assert (p.motor.rated_power_w, p.motor.peak_power_w) == (700.0, 2500.0)
    p = load_site2_params(path, overrides={'motor': {'peak_power_w': 30000.0}})
    assert (p.motor.rated_power_w, p.motor.peak_power_w) == (700.0, 30000.0)


def test_motor_limits_that_depend_on_another_parameter_name_it():
    """Each declared range alone is checked in test/test_site_parameters.py."""
    with pytest.raises(ParameterError) as info:
        load_site2_params(overrides={'motor.peak_power_w': 5000.0})
    assert str(info.value) == (
        'motor.peak_power_w = 5000.0: must be a number in [8000, 1000000] '
        '(at least motor.rated_power_w) [W]'
    )
    assert (info.value.name, info.value.unit) == ('motor.peak_power_w', 'W')
    with pytest.raises(
        ParameterError,
        match=re.escape(
            'motor.max_speed_rad_s = 80.0: must be a number in (80, 5000] '
            '(above motor.base_speed_rad_s) [rad/s]'
        ),
    ):
        load_site2_params(overrides={'motor.max_speed_rad_s': 80.0})
    with pytest.raises(
        ParameterError, match='motor.windage_loss_share = 0.2: must be a number with copper'
    ):
        load_site2_params(overrides={'motor.windage_loss_share': 0.2})


def test_unknown_keys_and_presets_are_errors(tmp_path):
    with pytest.raises(
        UnknownParameterError, match=r'vehicle.mass: unknown site-2 parameter .*vehicle.mass_kg'
    ):
        load_site2_params(_write(tmp_path, {'vehicle.mass': 1500.0}))
    with pytest.raises(UnknownParameterError, match='overrides'):
        load_site2_params(overrides={'motor.peak_power_kw': 25.0})
    with pytest.raises(ParameterError, match="preset = 'fast'"):
        load_site2_params(preset='fast')


def test_bad_files(tmp_path):
    with pytest.raises(ConfigFileError, match='cannot read'):
        load_site2_params(tmp_path / 'missing.yaml')
    path = tmp_path / 'other.yaml'
    path.write_text(yaml.safe_dump({'site1': {'ros__parameters': {'x': 1}}}))
    with pytest.raises(ConfigFileError, match="no 'site2' section"):
        load_site2_params(path)
    path.write_text('site2: [1, 2\n')
    with pytest.raises(ConfigFileError, match='not valid YAML'):
        load_site2_params(path)


def test_dataclasses_are_frozen_and_validated_directly():
    with pytest.raises(dataclasses.FrozenInstanceError):
        Site2Params().vehicle.mass_kg = 1.0  # type: ignore[misc]
    with pytest.raises(ParameterError, match='motor.max_speed_rad_s'):
        MotorParams(max_speed_rad_s=50.0)


def test_kernel_is_flat_floats_and_initial_state_is_at_rest():
    k = Site2Params().kernel()
    assert all(isinstance(v, float) for v in k)
    assert_allclose(k.motor_max_torque_nm, 25000.0 / 80.0)
    state = Site2Params().initial_state(4)
    assert state.shape == (4, NS2) and not state.any()
    with pytest.raises(ParameterError, match='batch = 0'):
        Site2Params().initial_state(0)
    with pytest.raises(ParameterError, match="preset = 'fast'"):
        Site2Params(preset='fast')
