"""The clock every stamp and timeout uses: CLOCK_MONOTONIC in integer nanoseconds.

It is the clock of ``client-lib/src/clock.rs``, machine-wide, so a stamp written here and one
written by the daemon can be subtracted.
"""

import ctypes
import ctypes.util
import time

_CLOCK_MONOTONIC = time.CLOCK_MONOTONIC
_TIMER_ABSTIME = 1  # <time.h>, Linux


def monotonic_now_ns():
    """CLOCK_MONOTONIC now, ns since an arbitrary machine-wide origin."""
    return time.clock_gettime_ns(_CLOCK_MONOTONIC)


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


_libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
_clock_nanosleep = _libc.clock_nanosleep
_clock_nanosleep.argtypes = [
    ctypes.c_int,
    ctypes.c_int,
    ctypes.POINTER(_Timespec),
    ctypes.POINTER(_Timespec),
]
_clock_nanosleep.restype = ctypes.c_int


def sleep_until_ns(deadline_ns):
    """Sleeps until ``deadline_ns`` on CLOCK_MONOTONIC (``clock_nanosleep``, TIMER_ABSTIME).

    A loop that sleeps to absolute instants does not add its own lateness to every period, as
    ``time.sleep`` of the remaining time does. A past deadline returns at once; a signal ends
    the sleep early (Python's handler then runs), so callers re-check their deadline.
    The GIL is released while it sleeps (ctypes releases it around foreign calls).
    """
    ts = _Timespec(deadline_ns // 1_000_000_000, deadline_ns % 1_000_000_000)
    _clock_nanosleep(_CLOCK_MONOTONIC, _TIMER_ABSTIME, ctypes.byref(ts), None)
