"""The project's one number check: is a value a finite number (or integer) within its bounds, and
if not, what would be allowed, in the words people write it. No ROS import, no error type: the
callers (the settings of :mod:`jackknife_ros.common.config`, the command line) raise their own.
"""
from __future__ import annotations

import math
from typing import Any


def _fmt(x: float) -> str:
    if float(x).is_integer() and abs(x) < 1e16:
        return str(int(x))
    return f'{x:g}'


def bounds_text(gt: float | None = None, ge: float | None = None, lt: float | None = None,
                le: float | None = None) -> str:
    """``'> 0'``, ``'in (0, 1]'``, ``'≥ 0'`` …: the allowed range as people write it."""
    lo = (f'({_fmt(gt)}' if gt is not None else f'[{_fmt(ge)}' if ge is not None else None)
    hi = (f'{_fmt(lt)})' if lt is not None else f'{_fmt(le)}]' if le is not None else None)
    if lo and hi:
        return f'in {lo}, {hi}'
    if lo:
        return f'> {_fmt(gt)}' if gt is not None else f'≥ {_fmt(ge)}'
    if hi:
        return f'< {_fmt(lt)}' if lt is not None else f'≤ {_fmt(le)}'
    return ''


def number_problem(value: Any, *, gt: float | None = None, ge: float | None = None,
                   lt: float | None = None, le: float | None = None, integer: bool = False,
                   unit: str = '') -> str | None:
    """Why ``value`` is not an acceptable number (None if it is): finite, of the right type, within
    the bounds. ``bool`` is never a number (YAML ``yes``/``on`` are booleans)."""
    def allowed(finite: bool = False) -> str:
        noun = ('finite ' if finite else '') + ('integer' if integer else 'number')
        if lt is None and le is None and (gt == 0 or ge == 0) and not (gt is not None and ge is not None):
            text = f'a {"positive" if gt == 0 else "non-negative"} {noun}'
        else:
            rng = bounds_text(gt, ge, lt, le)
            text = f'{"an" if noun[0] == "i" else "a"} {noun}{" " + rng if rng else ""}'
        return f'{text}{f" ({unit})" if unit else ""}'

    ok_type = isinstance(value, int) if integer else isinstance(value, (int, float))
    if isinstance(value, bool) or not ok_type:
        return f'must be {allowed()}, got {value!r}'
    x = float(value)
    if not math.isfinite(x):
        return f'must be {allowed(finite=True)}, got {value!r}'
    if ((gt is not None and not x > gt) or (ge is not None and not x >= ge)
            or (lt is not None and not x < lt) or (le is not None and not x <= le)):
        return f'must be {allowed()}, got {value!r}'
    return None
