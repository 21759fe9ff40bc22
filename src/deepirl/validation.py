"""The generic checks of configuration values, shared by every config dataclass of the library.

Each check returns the value normalised (``int``, ``float``, ``bool``) or raises
:class:`~deepirl.InputError` naming the field; :func:`set_frozen` stores the normalised value on a
frozen dataclass from its ``__post_init__``; :func:`check_key` checks a JAX PRNG key argument. :func:`integer_indices` checks
arrays of indices given by a user (states, actions, cells) and :func:`short_repr` quotes a bad value in
a message.
"""

from __future__ import annotations

import argparse
import numbers
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .errors import InputError

__all__ = ["check_int", "check_real", "check_bool", "check_key", "set_frozen", "resolve_config", "positive_int_text", "yes_no_text", "listed",
           "plural", "short_repr", "integer_indices", "INDEX_MAX"]

#: States, actions and cells are stored as int32: the largest index an input may hold.
INDEX_MAX = int(np.iinfo(np.int32).max)


def resolve_config(config: Any, config_type: type) -> Any:
    """``config``, or the defaults when ``None``; ``ValueError`` if it is of another type."""
    config = config_type() if config is None else config
    if not isinstance(config, config_type):
        raise InputError(f"config must be of type {config_type.__name__}, got {type(config).__name__}")
    return config


def listed(names: Any, limit: int = 5) -> str:
    """``'a', 'b', ... (12 in all)``: up to ``limit`` names for a message, ``none`` when there are none."""
    names = list(names)
    shown = ", ".join(repr(n) for n in names[:limit])
    if len(names) > limit:
        shown += f", ... ({len(names)} in all)"
    return shown or "none"


def plural(n: int, word: str) -> str:
    """``"1 map"``, ``"2 maps"``: a count and its noun, for messages."""
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def yes_no_text(text: str) -> bool:
    """A command-line option's ``yes``/``no`` (also ``true``/``false``) as a bool."""
    value = {"yes": True, "true": True, "no": False, "false": False}.get(text.strip().lower())
    if value is None:
        raise argparse.ArgumentTypeError(f"expected yes or no, got {text!r}")
    return value


def positive_int_text(text: str) -> int:
    """A command-line option's text as a positive integer (an argparse ``type``: its error is the usage message)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InputError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise InputError(f"{name} must be at least {minimum}, got {value}")
    return int(value)


def check_real(name: str, value: Any, low: float, high: float, *, open_low: bool = False, open_high: bool = False) -> float:
    """A float in ``[low, high]`` (ends excluded where ``open_*``); ``ValueError`` naming ``name`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not np.isfinite(float(value)):
        raise InputError(f"{name} must be a finite number, got {value!r}")
    value = float(value)
    too_low = value <= low if open_low else value < low
    too_high = value >= high if open_high else value > high
    if too_low or too_high:
        interval = f"{'(' if open_low else '['}{low:g}, {high:g}{')' if open_high else ']'}"
        raise InputError(f"{name} must lie in {interval}, got {value:g}")
    return value


def check_bool(name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def set_frozen(obj: Any, name: str, value: Any) -> None:
    """Store a normalised value on a frozen dataclass during ``__post_init__``."""
    object.__setattr__(obj, name, value)


def check_key(key: Any) -> None:
    """Raise ``ValueError`` unless ``key`` is a JAX PRNG key (typed, or a raw ``uint32[2]``)."""
    if isinstance(key, numbers.Integral):
        raise InputError(f"key must be a JAX PRNG key, got the integer {key}; pass seed={key} or jax.random.key({key})")
    dtype = getattr(key, "dtype", None)
    if dtype is not None and jnp.issubdtype(dtype, jax.dtypes.prng_key):
        if key.shape != ():
            raise InputError(f"expected one PRNG key, got an array of keys with shape {key.shape}; vmap over them instead")
        return
    if dtype == np.uint32 and getattr(key, "shape", None) == (2,):
        return
    raise InputError(f"key must be a JAX PRNG key such as jax.random.key(0), got {type(key).__name__} {getattr(key, 'shape', '')}")


# --- integer inputs (states, actions, cells) ---------------------------------------------------------


def short_repr(x: Any, limit: int = 60) -> str:
    """``repr(x)`` for an error message, NumPy scalars as Python values, cut to ``limit`` characters."""
    text = repr(_plain_value(x))
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _plain_value(x: Any) -> Any:
    """NumPy scalars (and cells of them) as Python values, for messages: ``True``, not ``np.True_``."""
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, (tuple, list)):
        return type(x)(_plain_value(v) for v in x)
    return x


def integer_indices(values: np.ndarray, valid: np.ndarray, what: str, where: Any, *, negative_ok: bool = False) -> np.ndarray:
    """``values`` as int64 where ``valid`` (0 elsewhere), refusing what is not a usable integer.

    ``where(index)`` names the offending element (``"trajectory i, step t"``). Integers and
    integer-valued floats pass; bools, non-integer or non-finite floats, negative values (unless
    ``negative_ok``), values beyond int32 and any other dtype are an error.
    """
    values = np.asarray(values)
    valid = np.broadcast_to(np.asarray(valid, bool), values.shape)

    def fail(bad: np.ndarray, why: str) -> None:
        index = tuple(int(j) for j in np.argwhere(bad)[0])
        raise InputError(f"{where(index)}: {what} {values[index].item()!r} {why}")

    kind = values.dtype.kind
    if kind == "b":
        if valid.any():
            fail(valid, f"is a bool, not an integer {what} index")
        return np.zeros(values.shape, np.int64)
    if kind == "f":
        finite = np.isfinite(values)
        if (valid & ~finite).any():
            fail(valid & ~finite, "is not a finite number")
        integral = finite & (values == np.round(np.where(finite, values, 0)))
        if (valid & ~integral).any():
            fail(valid & ~integral, "is not an integer (it would be truncated)")
    elif kind not in "iu":
        if valid.any():
            index = tuple(int(j) for j in np.argwhere(valid)[0])
            raise InputError(f"{where(index)}: {what} {short_repr(values[index])} is not an integer (dtype {values.dtype})")
        return np.zeros(values.shape, np.int64)
    if not negative_ok and (valid & (values < 0)).any():
        fail(valid & (values < 0), "is negative")
    huge = valid & ((values > INDEX_MAX) | (values < -INDEX_MAX))
    if huge.any():
        fail(huge, f"is too large (indices are int32, at most {INDEX_MAX})")
    if kind == "f":
        return np.where(valid, values, 0).astype(np.int64)  # padding may hold NaN
    return values.astype(np.int64)  # integers: padding kept as given
