"""The study's matrix over the whole WLTC class 3b: physics in every run, Ctrl-C on the CLI."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fcev_bringup.engine import balance_errors, simulate
from fcev_bringup.experiment import load_experiment
from fcev_site1.cycle import wltc_class3b


@pytest.fixture(scope="module")
def paper():
    exp = load_experiment()
    return exp, simulate(exp)


def test_physics_checks_hold_in_every_run_of_the_matrix(paper, record_property):
    exp, result = paper
    assert len(result.runs) == 16 and result.n_steps == 180_000
    errors = balance_errors(result)
    for b, run in enumerate(result.runs):
        record_property(f"{run.id}_bus_energy", float(errors["bus_energy"][b]))
        print(f"\n{run.id:<18} bus {errors['bus_energy'][b]:.2e}  unserved {errors['unserved'][b]:.2e}  "
              f"wheel {errors['wheel'][b]:.1e}  faraday {errors['faraday'][b]:.1e}  "
              f"distance {result.final('site2.distance')[b] / 1e3:.3f} km  SOC {result.final('site1.soc')[b]:.3f}",
              end="")
    # wheel: motor work - brake work = road-load work + kinetic energy (0.5 %); Faraday (0.1 %)
    assert np.all(errors["wheel"] < 5e-3)
    assert np.all(errors["faraday"] < 1e-3)
    # DC bus: the sources deliver what the motors drew (0.1 %) whenever site 1 follows the
    # received request (no compensation) and whenever there is no delay
    for b, run in enumerate(result.runs):
        if run.compensator.kind == "none" or run.delay_s["site2_to_site1"] == 0.0:
            assert errors["bus_energy"][b] < 1e-3, run.id
    # per site, in every run (with compensation site 1 serves the *estimated* request, so
    # the cross-site balance above is the coupling error, reported as bus_energy_error):
    # site 1 delivers exactly what it was asked for, P_fc + P_bat = p_req,rx - unserved
    source = result.total("fc_energy") + result.total("battery_energy")
    served = result.total("requested_energy") - result.total("unserved_energy")
    assert np.all(np.abs(source - served) <= 1e-9 * result.total("requested_abs"))
    # without compensation every delay still drives the cycle's 23.27 km (0.5 %)
    none = [b for b, r in enumerate(result.runs) if r.compensator.kind == "none"]
    assert_allclose(result.final("site2.distance")[none], wltc_class3b().distance_m(), rtol=5e-3)


def test_ctrl_c_keeps_finished_runs_and_a_consistent_manifest(tmp_path):
    out = tmp_path / "paper"
    env = dict(os.environ)
    proc = subprocess.Popen(
        [sys.executable, "-m", "fcev_bringup.cli", "experiment", "--out", str(out), "--jobs", "2", "--no-progress"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 60
    kept = 0
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            kept = len(json.loads((out / "manifest.json").read_text())["runs"])
        except (OSError, ValueError, KeyError):
            kept = 0
        if kept >= 1:
            break
        time.sleep(0.01)
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    runs = json.loads((out / "manifest.json").read_text())["runs"]
    bags = sorted(p.name for p in (out / "bags").iterdir())
    assert bags == sorted(r["id"] for r in runs)  # exactly the complete bags, no partial ones
    for r in runs:
        assert (out / r["bag"] / "metadata.yaml").is_file()
    if proc.returncode == 130:
        assert 1 <= len(runs) < 16
        assert b"interrupted" in err
    else:  # the machine was fast enough to finish before the signal
        assert proc.returncode == 0 and len(runs) == 16
