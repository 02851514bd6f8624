# SPDX-License-Identifier: Apache-2.0
"""Lambert W analysis and the fcev-lambda command line."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import brentq

from fcev_observer.errors import ParameterError, UnstableGainError
from fcev_observer.lambda_cli import main
from fcev_observer.stability import (
    analyse,
    characteristic_roots,
    check_gain,
    fastest_lambda,
    is_stable,
    rightmost_root,
    stable_lambda_range,
)


def _principal_root(lam: float, delay_s: float) -> complex:
    """Rightmost root of ``s + lam exp(-s t_d) = 0`` by bracketing, without Lambert W.

    For ``lam t_d <= 1/e`` the rightmost root is real and lies in ``[-1/t_d, 0)``,
    where ``f(s) = s + lam exp(-s t_d)`` changes sign. Above ``1/e`` it is complex:
    with ``s = (sigma + j theta) / t_d`` the real and imaginary parts of the equation
    give ``sigma = -theta cot(theta)`` and
    ``h(theta) = theta - lam t_d exp(theta cot(theta)) sin(theta) = 0``, which has its
    root in ``(0, pi)`` (``h < 0`` near 0, ``h -> pi`` at ``pi``).
    """
    x = lam * delay_s
    if x <= math.exp(-1.0):
        s = brentq(
            lambda s: s + lam * math.exp(-s * delay_s), -1.0 / delay_s, 0.0, xtol=1e-15, rtol=1e-15
        )
        return complex(s, 0.0)
    theta = brentq(
        lambda th: th - x * math.exp(th / math.tan(th)) * math.sin(th),
        1e-9,
        math.pi - 1e-9,
        xtol=1e-15,
        rtol=1e-15,
    )
    return complex(-theta / math.tan(theta), theta) / delay_s


@pytest.mark.parametrize('delay_s', [0.25, 0.4, 0.5])
@pytest.mark.parametrize('lam', [0.5, 1.0, 1.5, 4.0])
def test_roots_solve_the_characteristic_equation(delay_s, lam):
    roots = characteristic_roots(lam, delay_s, 7)
    assert_allclose(roots + lam * np.exp(-roots * delay_s), 0.0, atol=1e-9 * np.abs(roots).max())
    assert np.all(np.diff(roots.real) <= 1e-12)  # rightmost first
    # the rightmost root is the one found by bracketing the equation itself
    reference = _principal_root(lam, delay_s)
    assert abs(roots[0] - reference) <= 1e-9 * abs(reference)
    assert abs(rightmost_root(lam, delay_s) - reference) <= 1e-9 * abs(reference)
    assert (roots[0].real < 0) == is_stable(lam, delay_s)


@pytest.mark.parametrize('delay_s', [0.25, 0.4, 0.5])
def test_landmarks_of_the_gain(delay_s):
    assert stable_lambda_range(delay_s) == (0.0, pytest.approx(math.pi / 2 / delay_s))
    # boundary: s_0 = j*pi/(2 t_d) on the imaginary axis
    assert_allclose(
        rightmost_root(math.pi / 2 / delay_s, delay_s), 1j * math.pi / 2 / delay_s, atol=1e-9
    )
    # fastest non-oscillating: double root -1/t_d
    lam = fastest_lambda(delay_s)
    assert lam * delay_s == pytest.approx(1 / math.e)
    assert rightmost_root(lam, delay_s) == pytest.approx(-1.0 / delay_s)
    # it is the fastest: a little more or less gain decays slower
    for f in (0.9, 1.1):
        assert rightmost_root(f * lam, delay_s).real > -1.0 / delay_s
    assert rightmost_root(0.9 * lam, delay_s).imag == 0.0
    assert abs(rightmost_root(1.1 * lam, delay_s).imag) > 0.0


def test_check_gain_refuses_unstable_with_clear_message():
    check_gain(3.9, 0.4)
    with pytest.raises(UnstableGainError) as info:
        check_gain(4.0, 0.4)
    msg = str(info.value)
    assert msg.startswith('lambda = 4.0: ')
    assert 't_d = 0.4 s' in msg and '3.92699' in msg and 'pi/2' in msg
    with pytest.raises(UnstableGainError):
        check_gain(-0.1, 0.4)
    check_gain(4.0, 0.4, allow_unstable=True)
    with pytest.raises(ParameterError, match='delay = -1'):
        analyse(-1.0, 1.0)


def test_cli_json_gives_the_rightmost_root_of_the_characteristic_equation(capsys):
    assert main(['--delay', '0.4', '--lambda', '1.5', '--json']) == 0
    payload = json.loads(capsys.readouterr().out)
    out = payload['error_system']['site1_to_site2']
    assert out == payload['error_system']['site2_to_site1']
    # the error system is stable; the closed loop around it is not (test_loop_model.py)
    assert out['stable'] is True and payload['closed_loop']['stable'] is False
    assert payload['stable'] is False
    assert out['lambda_max'] == pytest.approx(math.pi / 0.8)
    assert out['lambda_fastest'] == pytest.approx(1 / (math.e * 0.4))
    # independent reference: bracketing (no Lambert W); s_0 = -1.676 + 2.406j 1/s
    s0 = _principal_root(1.5, 0.4)
    assert_allclose(out['rightmost_root'], [s0.real, s0.imag], rtol=1e-9)
    assert abs(s0 + 1.5 * np.exp(-s0 * 0.4)) < 1e-12
    assert main(['--delay', '0.4', '--lambda', '4.0', '--json']) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload['error_system']['site1_to_site2']['stable'] is False
    assert payload['closed_loop']['power_observers_stable'] is False


def test_cli_text_defaults_to_fastest(capsys):
    assert main(['--delay', '0.5']) == 0
    out = capsys.readouterr().out
    assert 'STABLE' in out and 'lambda*t_d = 0.367879' in out and '-2 +0j' in out


@pytest.mark.parametrize(
    'argv',
    [
        ['--delay', '0'],
        ['--delay', 'abc'],
        ['--lambda', '1'],
        ['--delay', '0.4', '--lambda', '0'],
        ['--delay', '0.4', '--plot', 'x.pdf'],
        ['--delay', '0.4', '--branches', '0'],
    ],
)
def test_cli_bad_arguments_exit_2_with_one_line(argv, lambda_cli_error):
    err = lambda_cli_error(argv)
    assert err.count('\n') == 0 and 'error' in err


@pytest.mark.parametrize('suffix', ['png', 'svg'])
def test_cli_plot(tmp_path, capsys, suffix):
    path = tmp_path / f'locus.{suffix}'
    assert main(['--delay', '0.25', '--lambda', '1.0', '--plot', str(path)]) == 0
    data = path.read_bytes()
    assert data.startswith(b'\x89PNG') if suffix == 'png' else b'<svg' in data[:2000]
    assert len(data) > 5000
