"""JSON text of the values Python passes to the native: NumPy scalars and arrays become the
numbers and lists they hold (``np.int64(5)`` is 5, ``np.float32(0.1)`` is the float32's
value as a double), anything else that json cannot write is a TypeError naming its type."""

import json


def _plain(value):
    if type(value).__module__ == "numpy" and hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"{type(value).__name__!r} is not one of numbers, strings, lists, dicts")


def dumps(value):
    try:
        return json.dumps(value, default=_plain, allow_nan=False)
    except ValueError as e:
        if "Out of range float" in str(e):  # json's own words for NaN and infinities
            raise ValueError("NaN and infinities are not numbers a config holds") from e
        raise
