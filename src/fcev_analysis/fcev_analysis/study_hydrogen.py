# SPDX-License-Identifier: Apache-2.0
"""How the study's hydrogen (Table 13) is read, and the stack efficiency each reading implies.

The study prints hydrogen in ``gal``: read as US gallons of hydrogen at 35 MPa and 15 °C
(:data:`H2_DENSITY_35MPA_KG_PER_M3`), the reading under which the study's own fuel cell
energy gives a plausible stack efficiency (:func:`hydrogen_note` states it, with the
efficiency under every other unit the file may name).

References
----------
Leachman, J. W., Jacobsen, R. T., Penoncello, S. G., Lemmon, E. W. (2009). Fundamental
equations of state for parahydrogen, normal hydrogen, and orthohydrogen. J. Phys. Chem.
Ref. Data 38(3), 721-748 (the density at 35 MPa and 288.15 K).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .energy import EnergyRow
    from .study_file import StudyTables

__all__ = [
    'H2_DENSITY_35MPA_KG_PER_M3',
    'H2_LHV_J_PER_KG',
    'HYDROGEN_G_PER_UNIT',
    'US_GALLON_M3',
    'hydrogen_note',
    'hydrogen_reading',
]

#: Density of normal hydrogen at 35 MPa and 15 °C [kg/m^3] (Leachman et al. 2009).
H2_DENSITY_35MPA_KG_PER_M3 = 23.99
#: One US gallon [m^3].
US_GALLON_M3 = 3.785411784e-3
#: Lower heating value of hydrogen [J/kg] (the value of the study and of our fuel cell
#: model, docs/models.md).
H2_LHV_J_PER_KG = 1.2e8
#: Hydrogen units the file may name, and grams per unit (``gal``: US gallons of hydrogen at
#: 35 MPa and 15 °C, the reading stated above).
HYDROGEN_G_PER_UNIT = {
    'g': 1.0,
    'kg': 1000.0,
    'gal': H2_DENSITY_35MPA_KG_PER_M3 * US_GALLON_M3 * 1000.0,
}


def _efficiency(fuel_cell_kj: float, hydrogen_g: float) -> float:
    """Mean stack efficiency [-] of a fuel cell energy [kJ] from a hydrogen mass [g] (LHV)."""
    return (
        fuel_cell_kj * 1e3 / (hydrogen_g * 1e-3 * H2_LHV_J_PER_KG)
        if hydrogen_g > 0
        else float('nan')
    )


def hydrogen_note(study: StudyTables) -> str:
    """How Table 13's unit is read, with the efficiency each candidate unit implies."""
    amount = float(study.energy['hydrogen'][0, 0])
    fc = float(study.energy['fuel_cell_energy_kj'][0, 0])
    eta = {u: _efficiency(fc, amount * g) for u, g in HYDROGEN_G_PER_UNIT.items()}
    others = ' or '.join(f'{100 * e:.3g} % in {u}' for u, e in eta.items() if u != 'gal')
    return (
        f'Table 13 prints hydrogen in "{study.hydrogen_unit}". Read as US gallons of '
        f'hydrogen at 35 MPa and 15 °C ({H2_DENSITY_35MPA_KG_PER_M3:g} kg/m³, 1 gal = '
        f"{HYDROGEN_G_PER_UNIT['gal']:.1f} g), the study's {amount:g} gal with its "
        f'{fc:g} kJ of fuel cell energy at {study.delays_ms[0]:g} ms mean a stack '
        f'efficiency of {100 * eta["gal"]:.0f} % (LHV), a usual figure for a PEM stack, '
        f'where the same numbers would mean {others}. Our hydrogen is converted to that '
        'unit.'
    )


def hydrogen_reading(
    study: StudyTables, row_e: EnergyRow, i: int, j: int, g_per_unit: float
) -> str:
    """The study's hydrogen of cell ``(i, j)`` of Table 13 in grams, and the stack
    efficiency it implies beside ours (row ``row_e``)."""
    grams = float(study.energy['hydrogen'][i, j]) * g_per_unit
    eta_s = _efficiency(float(study.energy['fuel_cell_energy_kj'][i, j]), grams)
    eta_o = _efficiency(row_e.fuel_cell_energy_kj, row_e.hydrogen_g)
    if study.hydrogen_unit == 'gal':
        head = (
            f'the study prints "gal"; read as US gallons of H2 at 35 MPa and 15 °C '
            f'({H2_DENSITY_35MPA_KG_PER_M3:g} kg/m³), {study.energy["hydrogen"][i, j]:g} gal '
            f'= {grams:.1f} g'
        )
    else:
        head = (
            f"the study's {study.energy['hydrogen'][i, j]:g} {study.hydrogen_unit} = {grams:.1f} g"
        )
    return (
        f'{head}, which with its own fuel cell energy means a mean stack efficiency of '
        f'{100 * eta_s:.0f} % (LHV); ours {row_e.hydrogen_g:.1f} g, {100 * eta_o:.0f} %'
    )
