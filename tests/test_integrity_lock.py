"""One writer per run folder: ``run.lock`` refuses a second run while the first holds it,
is taken over (with a warning) once its holder died, even by kill -9, and is refused when
another host left it. Real processes and real ``flock``; nothing mocked."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import warnings

import pytest

from sumo_grid.study.run_lock import (
    LOCK,
    RunLockedError,
    StaleLockWarning,
    hold_run_lock,
    read_lock,
)

HOLDER = """
import sys, time
from sumo_grid.study.run_lock import hold_run_lock
with hold_run_lock(sys.argv[1], "cafe"):
    print("held", flush=True)
    time.sleep(600)
"""


def holder(run_dir):
    """A process holding ``run_dir``'s lock (it says so on stdout once it does)."""
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(run_dir)],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_the_lock_records_its_holder_and_goes_at_the_end(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with hold_run_lock(tmp_path, "abc123") as info:
            on_disk = read_lock(tmp_path)
            assert on_disk == info
            assert (on_disk["pid"], on_disk["host"], on_disk["config"]) == (
                os.getpid(), socket.gethostname(), "abc123")
            assert on_disk["started"]
    assert not (tmp_path / LOCK).exists()
    with hold_run_lock(tmp_path, "again"):  # the next run goes in without a warning
        pass


def test_a_second_writer_is_refused_while_the_first_runs(tmp_path):
    proc = holder(tmp_path)
    try:
        pattern = (f"is being written by process {proc.pid} on {socket.gethostname()} "
                   r"since .* \(config cafe\)")
        with pytest.raises(RunLockedError, match=pattern) as err, \
                hold_run_lock(tmp_path, "other"):
            pass
        assert "\n" not in str(err.value)
        assert read_lock(tmp_path)["pid"] == proc.pid  # the holder's record is untouched
    finally:
        proc.terminate()
        proc.wait()


def test_the_lock_of_a_killed_run_is_taken_over_with_a_warning(tmp_path):
    proc = holder(tmp_path)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert read_lock(tmp_path)["pid"] == proc.pid  # kill -9 left the file behind
    with pytest.warns(StaleLockWarning, match=f"took over the lock of process {proc.pid}"), \
            hold_run_lock(tmp_path, "next") as info:
        assert read_lock(tmp_path) == info and info["pid"] == os.getpid()
    assert not (tmp_path / LOCK).exists()


def test_a_lock_left_by_another_host_is_refused_and_kept(tmp_path):
    left = {"pid": 1, "host": "elsewhere.example", "started": "then", "config": "x"}
    (tmp_path / LOCK).write_text(json.dumps(left))
    with pytest.raises(RunLockedError, match=f"left by process 1 on elsewhere.example.*Fix: "
                                             f"once it has ended, delete {tmp_path / LOCK}"), \
            hold_run_lock(tmp_path, "mine"):
        pass
    assert read_lock(tmp_path) == left


def test_sweep_runs_into_one_folder_go_in_turn(tmp_path):
    out = tmp_path / "one"
    proc = subprocess.run([sys.executable, "-m", "sumo_grid.run", "-m", "seed=0,1",
                           "stages=[rollout]", "budget=tiny", f"out={out}", "progress=false"],
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.count("[rollout] running") == 2  # each took the lock in turn
    assert "StaleLockWarning" not in proc.stderr and not (out / LOCK).exists()
    assert json.loads((out / "run.json").read_text())["config"]["seed"] == 1
