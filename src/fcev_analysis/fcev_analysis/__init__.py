# SPDX-License-Identifier: Apache-2.0
"""Analysis of FCEV test bags.

Fidelity indicators, transparency statistics, energy tables, figures and reports.
"""

from __future__ import annotations

__all__ = ['__version__']

__version__ = '0.1.0'
