"""The line every benchmark prints about the machine it ran on."""

from __future__ import annotations

import os
import platform

import numpy as np


def machine_line(*extra: str) -> str:
    """CPU, core counts, Python and numpy versions, then ``extra`` parts."""
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        usable = os.cpu_count()
    parts = [
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs ({usable} usable)",
        f"Python {platform.python_version()}, numpy {np.__version__}",
        *extra,
    ]
    return "; ".join(parts)
