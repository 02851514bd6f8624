# SPDX-License-Identifier: Apache-2.0
"""store_row writes one row of a batch array in column order and nothing else."""

from __future__ import annotations

import numba
import numpy as np

from fcev_common.kernels import store_row


@numba.njit(cache=True)
def _fill(array, values):
    for b in range(array.shape[0]):
        store_row(array, b, (values[b, 0], values[b, 1], values[b, 2]))


def test_each_row_gets_its_values_in_column_order():
    values = np.arange(12.0).reshape(4, 3) + 0.5
    array = np.zeros((4, 3))
    _fill(array, values)
    np.testing.assert_array_equal(array, values)


def test_a_shorter_tuple_leaves_the_remaining_columns_and_other_rows_alone():
    array = np.full((3, 5), -1.0)
    store_row(array, 1, (7.0, 8.0))
    expected = np.full((3, 5), -1.0)
    expected[1, :2] = (7.0, 8.0)
    np.testing.assert_array_equal(array, expected)
