"""The record a stage's state is saved as, and its flat vector.

Every stage of the loop (the plate, the sensor conditioning, the estimator, the controller, the
allocator) keeps what it needs from one block to the next in its own objects, and exposes it through
two methods:

``checkpoint()``
    The stage's state as one record: a :class:`typing.NamedTuple` of copies (numpy arrays, numbers,
    flags, and the stage's own policy objects where it has some). Nothing the stage does later changes
    a record it gave.
``restore(record)``
    Back to that state; the next block gives the same numbers, bit for bit, as the block after the
    checkpoint did.

The kernels' step on that state is the stage's block kernel (``plate_block``, ``condition_block``,
``estimate_block``, ``control_step``, ``allocate``), which updates the stage's arrays in place: a
checkpoint is a copy of exactly those arrays. A record of records (the closed loop's) is a record too.

:func:`flatten` and :func:`unflatten` turn the continuous part of a record (its float arrays and float
numbers, in field order, depth first) into one vector and back: what a numerical linearisation
perturbs. Integers, flags, strings and objects are the discrete part and pass through unchanged, and so
does a :class:`Memory`: data a stage keeps that does not act on its next blocks (the estimator's samples
older than its window, kept for a later redesign to a longer window).
"""
from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

__all__ = ["Memory", "is_record", "flatten", "unflatten", "field_slices"]


class Memory(NamedTuple):
    """An array a record keeps that is not part of its continuous state: :func:`flatten` passes over it.

    Parameters
    ----------
    array : ndarray
        The data (a copy).
    """

    array: np.ndarray


def is_record(value: Any) -> bool:
    """Whether a value is a state record (a NamedTuple other than :class:`Memory`).

    Parameters
    ----------
    value : object

    Returns
    -------
    bool
    """
    return isinstance(value, tuple) and hasattr(value, "_fields") and not isinstance(value, Memory)


def _is_float_array(value: Any) -> bool:
    return isinstance(value, np.ndarray) and value.dtype == np.float64


def _is_float(value: Any) -> bool:
    return isinstance(value, float)


def flatten(record) -> np.ndarray:
    """The continuous part of a record as one vector.

    Parameters
    ----------
    record : NamedTuple
        A stage's :meth:`checkpoint` (records nested in it are taken depth first).

    Returns
    -------
    ndarray, shape (n,)
        Its float64 arrays (flattened in C order) and float numbers, in field order; SI units of each field.
    """
    parts = []
    for value in record:
        if is_record(value):
            parts.append(flatten(value))
        elif _is_float_array(value):
            parts.append(value.reshape(-1))
        elif _is_float(value):
            parts.append(np.array([value]))
    return np.concatenate(parts) if parts else np.zeros(0)


def unflatten(record, x):
    """A copy of a record with its continuous part taken from a vector (the inverse of :func:`flatten`).

    Parameters
    ----------
    record : NamedTuple
        The record whose structure, shapes and discrete part the result keeps.
    x : array_like, shape (n,)
        The continuous part, as :func:`flatten` orders it.

    Returns
    -------
    NamedTuple
        Of the type of `record`.

    Raises
    ------
    ValueError
        If `x` has not the length of ``flatten(record)``.
    """
    x = np.asarray(x, dtype=float).reshape(-1)
    out, used = _unflatten(record, x, 0)
    if used != x.size:
        raise ValueError(f"the record has {used} continuous entries, the vector {x.size}")
    return out


def _unflatten(record, x, at: int):
    values = []
    for value in record:
        if is_record(value):
            value, at = _unflatten(value, x, at)
        elif _is_float_array(value):
            n = value.size
            if at + n > x.size:
                raise ValueError(f"the vector has {x.size} entries, the record more")
            value, at = x[at:at + n].reshape(value.shape).copy(), at + n
        elif _is_float(value):
            if at + 1 > x.size:
                raise ValueError(f"the vector has {x.size} entries, the record more")
            value, at = float(x[at]), at + 1
        values.append(value)
    return type(record)(*values), at


def field_slices(record, prefix: str = "") -> dict:
    """Where each continuous field of a record lies in its flat vector.

    Parameters
    ----------
    record : NamedTuple
        A record (nested records named ``outer.inner``).
    prefix : str, optional
        Prepended to the names.

    Returns
    -------
    dict of str to slice
        Field name -> its slice of ``flatten(record)``; fields without a continuous part are absent.
    """
    slices, at = {}, 0

    def walk(rec, name_prefix):
        nonlocal at
        for name, value in zip(rec._fields, rec):
            full = f"{name_prefix}{name}"
            if is_record(value):
                walk(value, full + ".")
            elif _is_float_array(value):
                slices[full] = slice(at, at + value.size)
                at += value.size
            elif _is_float(value):
                slices[full] = slice(at, at + 1)
                at += 1

    walk(record, prefix)
    return slices
