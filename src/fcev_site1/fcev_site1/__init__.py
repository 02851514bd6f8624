# SPDX-License-Identifier: Apache-2.0
"""Site 1 of the FCEV distributed test platform.

Drive cycle, driver, energy management, PEM fuel cell system and battery models, and the
site-1 node.
"""

from __future__ import annotations

from .cycle import DriveCycle, load_cycle, load_cycle_csv, wltc_class3b
from .errors import (
    ConfigFileError,
    CycleError,
    FcevSite1Error,
    ParameterError,
    UnknownParameterError,
)
from .site import (
    NO1,
    NS1,
    PRESETS,
    SITE1_OUTPUTS,
    SITE1_STATE,
    Site1Kernel,
    Site1Params,
    load_site1_params,
    site1_step,
)

__all__ = [
    'DriveCycle',
    'load_cycle',
    'load_cycle_csv',
    'wltc_class3b',
    'ConfigFileError',
    'CycleError',
    'FcevSite1Error',
    'ParameterError',
    'UnknownParameterError',
    'NO1',
    'NS1',
    'PRESETS',
    'SITE1_OUTPUTS',
    'SITE1_STATE',
    'Site1Kernel',
    'Site1Params',
    'load_site1_params',
    'site1_step',
]
