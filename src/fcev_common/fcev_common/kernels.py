"""Helpers shared by the batch step kernels of both sites (no ``rclpy``).

Every ``*_step`` kernel writes one row of its state and output arrays per run: the
values of a row are collected in a tuple in the order of the module's column names
(e.g. ``FC_OUTPUTS``) and stored with :func:`store_row`, so the order is stated once,
by the tuple of names, and not again by one assignment per column.
"""

from __future__ import annotations

import numba

__all__ = ['store_row']


@numba.njit(cache=True)
def store_row(array, b, values):
    """Store ``values`` in row ``b`` of ``array``: ``array[b, c] = values[c]``.

    Parameters
    ----------
    array : ndarray, shape (batch, n)
        State or output array of a batch.
    b : int
        Row (run) to write.
    values : tuple of float
        One value per column, ``len(values) <= n``, in column order.
    """
    for c in range(len(values)):
        array[b, c] = values[c]
