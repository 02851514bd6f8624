# SPDX-License-Identifier: Apache-2.0
"""Site 2 of the FCEV distributed test platform.

Four in-wheel e-motors and longitudinal vehicle dynamics, and the site-2 node.
"""

from __future__ import annotations

from fcev_site2.errors import ConfigFileError, FcevSite2Error, ParameterError, UnknownParameterError
from fcev_site2.params import PRESETS, Site2Kernel, Site2Params, load_site2_params
from fcev_site2.site import NO2, NS2, SITE2_OUTPUTS, SITE2_STATE, site2_step

__all__ = [
    'ConfigFileError',
    'FcevSite2Error',
    'ParameterError',
    'UnknownParameterError',
    'PRESETS',
    'Site2Kernel',
    'Site2Params',
    'load_site2_params',
    'NO2',
    'NS2',
    'SITE2_OUTPUTS',
    'SITE2_STATE',
    'site2_step',
]
