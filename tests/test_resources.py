"""Creating, resetting and closing environments many times leaks neither memory nor
processes (libsumo has had both: eclipse-sumo/sumo #13895, #14659, #8945)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

CYCLES = textwrap.dedent("""
    import os, resource, sys
    import sumo_grid
    backend, n = sys.argv[1], int(sys.argv[2])
    def rss():
        return int(open("/proc/self/statm").read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    marks = []
    for i in range(n):
        env = sumo_grid.make_env("4lane", seed=i, duration=2, warmup=5, backend=backend)
        env.reset(seed=i)
        env.step({a: 1 for a in env.agents})
        env.close()
        if i in (n // 5, n - 1):
            marks.append(rss())
    children = []
    for stat in os.listdir("/proc"):
        if stat.isdigit():
            try:
                fields = open(f"/proc/{stat}/stat").read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == os.getpid():
                children.append(stat)
    print(marks[0], marks[1], len(children))
""")


def cycle(backend: str, n: int) -> tuple[int, int, int]:
    proc = subprocess.run([sys.executable, "-c", CYCLES, backend, str(n)], capture_output=True,
                          text=True, timeout=900, check=True)
    first, last, children = map(int, proc.stdout.split()[-3:])
    return first, last, children


def test_libsumo_cycles_do_not_leak():
    first, last, children = cycle("libsumo", 500)
    assert last - first < 40 * 2**20, f"RSS grew by {(last - first) / 2**20:.1f} MiB"
    assert children == 0


def test_traci_cycles_leave_no_processes():
    _, _, children = cycle("traci", 15)
    assert children == 0


@pytest.mark.expensive
def test_thousands_of_cycles():
    first, last, _ = cycle("libsumo", 3000)
    assert last - first < 60 * 2**20
