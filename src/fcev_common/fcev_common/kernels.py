# SPDX-License-Identifier: Apache-2.0
"""Helpers shared by the batch step kernels of both sites (no ``rclpy``).

Every ``*_step`` kernel writes one row of its state and output arrays per run: the
values of a row are collected in a tuple in the order of the module's column names
(e.g. ``FC_OUTPUTS``) and stored with :func:`store_row`, so the order is stated once,
by the tuple of names, and not again by one assignment per column.
"""

from __future__ import annotations

from numba import types
from numba.extending import overload

__all__ = ['store_row']


def store_row(array, b, values):
    """Store ``values`` in row ``b`` of ``array``: ``array[b, c] = values[c]``.

    Callable from Python and from ``numba.njit`` code.

    Parameters
    ----------
    array : ndarray, shape (batch, n)
        State or output array of a batch.
    b : int
        Row (run) to write.
    values : tuple of float
        One value per column, ``len(values) <= n``, in column order.
    """
    for c, value in enumerate(values):
        array[b, c] = value


@overload(store_row)
def _store_row_compiled(array, b, values):
    """Compiled :func:`store_row`: one store per column at a constant index.

    A loop over the tuple with a variable index makes numba copy the tuple to the stack
    and load each element back, about six times slower than plain stores for a row of
    20 columns; so the body is written out for the tuple's length.
    """
    if not isinstance(values, types.BaseTuple):
        return None
    body = ''.join(f'    array[b, {c}] = values[{c}]\n' for c in range(len(values)))
    namespace: dict[str, object] = {}
    exec('def store(array, b, values):\n' + (body or '    pass\n'), namespace)
    return namespace['store']
