# SPDX-License-Identifier: Apache-2.0
"""Energy figures per run (docs/models.md, Analysis indicators).

Notes
-----
- hydrogen [g]: final ``h2_consumed`` of ``/site1/fuel_cell/state`` times 1000;
- fuel cell output energy [kJ]: trapezoidal integral of ``power`` of
  ``/site1/fuel_cell/state`` over its stamps, / 1000;
- battery output energy [kJ]: the same for ``/site1/battery/power`` (+ discharged);
- source energy [kJ]: their sum;
- final SOC [-]: last ``percentage`` of ``/site1/battery/state``;
- distance [m]: last ``distance`` of ``/site2/vehicle/state``; hydrogen per distance
  [kg/100 km] = hydrogen / distance.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .runs import Run, RunSet

__all__ = ['EnergyRow', 'compute_energy', 'run_energy']


@dataclass(frozen=True)
class EnergyRow:
    """Energy figures of one run (units in the field names)."""

    run_id: str
    delay: str
    config: str
    hydrogen_g: float
    fuel_cell_energy_kj: float
    battery_energy_kj: float
    source_energy_kj: float
    final_soc: float
    distance_m: float
    hydrogen_kg_per_100km: float


def run_energy(run: Run) -> EnergyRow:
    """Energy figures of one run."""
    t_fc, p_fc = run.series('/site1/fuel_cell/state', 'power')
    t_b, p_b = run.series('/site1/battery/power', 'power')
    e_fc = float(np.trapezoid(p_fc, t_fc)) / 1000.0
    e_b = float(np.trapezoid(p_b, t_b)) / 1000.0
    h2_g = float(run.topics['/site1/fuel_cell/state'].fields['h2_consumed'][-1]) * 1000.0
    dist = float(run.topics['/site2/vehicle/state'].fields['distance'][-1])
    per100 = h2_g / 1000.0 / (dist / 100e3) if dist > 0 else float('nan')
    return EnergyRow(
        run.spec.run_id,
        run.spec.delay_label,
        run.spec.config_label,
        h2_g,
        e_fc,
        e_b,
        e_fc + e_b,
        float(run.topics['/site1/battery/state'].fields['percentage'][-1]),
        dist,
        per100,
    )


def compute_energy(runset: RunSet) -> list[EnergyRow]:
    """Energy figures of every run, in run order."""
    return [run_energy(r) for r in runset.runs]
