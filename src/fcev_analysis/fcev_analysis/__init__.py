"""Analysis of FCEV test bags: fidelity indicators, transparency statistics, energy tables, figures and reports."""
