# SPDX-License-Identifier: Apache-2.0
"""Parameter machinery of site 1: the shared checks of :mod:`fcev_common.checks`.

Every site-1 parameter set is a frozen dataclass whose fields are declared with
:func:`param`. The field metadata carries the unit, the allowed range and a one-line
description, so one declaration drives validation (:func:`validate_fields`), the
generated parameter file (:func:`fcev_site1.site.site1_parameter_file`) and the README
table (:func:`field_docs`). The functions here are those of :mod:`fcev_common.checks`
raising the site-1 exceptions of :mod:`fcev_site1.errors`.

Parameter files use the ROS 2 parameter-file layout::

    site1:
      ros__parameters:
        ambient_temperature_k: 298.15
        fuel_cell:
          n_cells: 22

Nested mappings are flattened with dots (``fuel_cell.n_cells``) exactly as ROS 2
does, so the same file configures the offline engine and the site-1 node.
"""

from __future__ import annotations

from fcev_common.checks import (
    ROS_IGNORED_KEYS,
    allowed_text,
    field_rows,
    flatten,
    param,
    text_param,
)

from .errors import CHECKS

__all__ = [
    'param',
    'text_param',
    'validate_fields',
    'flatten',
    'read_ros_parameter_file',
    'check_known',
    'field_docs',
    'allowed_text',
    'ROS_IGNORED_KEYS',
]

# The site-1 names of the shared checks (the model modules and fcev_site1.site use them).
#: ``validate_fields(obj, section)``: check and normalise the :func:`param` fields of a
#: dataclass in ``__post_init__`` (raises :class:`~fcev_site1.errors.ParameterError`).
validate_fields = CHECKS.fields
#: ``check_known(names, known, source)``: raise
#: :class:`~fcev_site1.errors.UnknownParameterError` for a name site 1 does not have.
check_known = CHECKS.known
#: ``read_ros_parameter_file(path, node)``: flattened parameters of ``node`` from a ROS 2
#: parameter file (raises :class:`~fcev_site1.errors.ConfigFileError`).
read_ros_parameter_file = CHECKS.parameter_file
#: ``field_docs(cls, section)``: rows ``(dotted name, default, unit, allowed, description)``.
field_docs = field_rows
