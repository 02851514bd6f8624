# SPDX-License-Identifier: Apache-2.0
"""Published physical constants the physics tests check the models against.

They are restated here on purpose, independent of the constants in the model code, so
that a wrong constant in a model makes the tests fail.
"""

#: Faraday constant [C/mol], CODATA 2018 (exact in the 2019 SI: e N_A).
FARADAY_C_PER_MOL = 96485.33212
#: Molar mass of H2 [kg/mol], 2 x 1.00794 g/mol (IUPAC standard atomic weight of H).
H2_MOLAR_MASS_KG_PER_MOL = 2.01588e-3
#: Lower heating value of H2 [J/kg], 119.96 MJ/kg (PNNL Hydrogen Data Book, "Lower and
#: Higher Heating Values of Hydrogen and Other Fuels"); the SPEC rounds it to
#: 1.2e5 kJ/kg, the value the fuel cell reports its efficiency with.
H2_LHV_J_PER_KG = 119.96e6
#: The SPEC's rounded lower heating value of H2 [J/kg] (1.2e5 kJ/kg).
H2_LHV_SPEC_J_PER_KG = 1.2e8
