"""The machine a benchmark ran on, for the figures in BENCHMARKS.md."""

from __future__ import annotations

import os
import platform
from pathlib import Path


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else what :mod:`platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def machine(load: bool = False) -> str:
    """``"<cpu model>, <n> cores"``, with the 1-minute load average when ``load``."""
    text = f"{cpu_model()}, {os.cpu_count()} cores"
    return text + (f", load {os.getloadavg()[0]:.1f}" if load else "")
