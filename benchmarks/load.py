"""The load a benchmark ran under: what else used the machine's cores while it ran.

A `make bench` figure measured beside another job is not the figure of a quiet machine, and a
ratio measured side by side hides only part of it (two threads share the cores with the other
job unevenly). So `table.py` names, per script, the CPU time that other processes took during
it, as a share of all cores, and the time the hypervisor gave to other guests ("steal"), both
from the kernel's counters (`/proc/stat`) less the script's own CPU time (`getrusage`).
"""

from __future__ import annotations

import os
import resource
import time
from dataclasses import dataclass

# /proc/stat's cpu line: user nice system idle iowait irq softirq steal [guest guest_nice]
_BUSY = (0, 1, 2, 5, 6)  # user, nice, system, irq, softirq (guest time is inside user already)
_IDLE = (3, 4)
_STEAL = 7


@dataclass(frozen=True)
class Sample:
    """Counters at one moment: the machine's busy / steal / all jiffies, our own CPU seconds."""

    busy: int
    steal: int
    total: int
    own_s: float
    wall: float
    loadavg: float


@dataclass(frozen=True)
class Load:
    """What ran beside a benchmark between two samples."""

    others: float  # other processes' CPU time / (cores x wall time), 0..1
    steal: float  # time the hypervisor gave to other guests / (cores x wall time), 0..1
    loadavg: tuple[float, float]  # the 1-minute load average at start and end
    cores: int
    seconds: float

    def text(self) -> str:
        return (
            f"other processes {self.others:.0%} of {self.cores} cores, steal {self.steal:.0%}, "
            f"load average {self.loadavg[0]:.1f} -> {self.loadavg[1]:.1f}"
        )

    def as_dict(self) -> dict:
        return {
            "others": round(self.others, 4),
            "steal": round(self.steal, 4),
            "loadavg": list(self.loadavg),
            "cores": self.cores,
            "seconds": round(self.seconds, 1),
        }


def parse_cpu_line(line: str) -> tuple[int, int, int]:
    """(busy, steal, total) jiffies of /proc/stat's aggregate `cpu ...` line."""
    parts = line.split()
    if not parts or parts[0] != "cpu":
        raise ValueError(f"not /proc/stat's cpu line: {line!r}")
    v = [int(x) for x in parts[1:9]] + [0] * max(0, 8 - len(parts[1:9]))
    busy = sum(v[i] for i in _BUSY)
    steal = v[_STEAL]
    return busy, steal, busy + steal + sum(v[i] for i in _IDLE)


def sample(stat_path: str = "/proc/stat") -> Sample | None:
    """The counters now; None where the kernel has no /proc/stat (not Linux)."""
    try:
        with open(stat_path) as f:
            busy, steal, total = parse_cpu_line(f.readline())
    except (OSError, ValueError):
        return None
    own = 0.0
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        r = resource.getrusage(who)
        own += r.ru_utime + r.ru_stime
    return Sample(busy, steal, total, own, time.monotonic(), os.getloadavg()[0])


def between(a: Sample, b: Sample, cores: int, hz: int) -> Load:
    """The load between samples `a` and `b` (ours taken out), on `cores` cores at `hz` jiffies/s."""
    wall = max(b.wall - a.wall, 1e-9)
    capacity = cores * wall
    others_s = (b.busy - a.busy) / hz - (b.own_s - a.own_s)
    steal_s = (b.steal - a.steal) / hz
    # jiffies are counted at hz, our rusage more finely: a quiet run may come out a hair below 0
    return Load(
        others=min(max(others_s / capacity, 0.0), 1.0),
        steal=min(max(steal_s / capacity, 0.0), 1.0),
        loadavg=(a.loadavg, b.loadavg),
        cores=cores,
        seconds=wall,
    )


class Meter:
    """`with Meter() as m: ...` then `m.load` (None off Linux)."""

    def __init__(self) -> None:
        self.load: Load | None = None
        self._a: Sample | None = None

    def __enter__(self) -> Meter:
        self._a = sample()
        return self

    def __exit__(self, *exc) -> None:
        b = sample()
        if self._a is not None and b is not None:
            # the counters are machine-wide: all online cores, not only those we may use
            self.load = between(self._a, b, os.cpu_count() or 1, os.sysconf("SC_CLK_TCK"))
