"""What a long run meets: SIGTERM (a cluster scheduler's, ``kill``'s) ends it as Ctrl-C
does, and a full disk names the file being written; the same command then resumes, with
the results of a run that was never stopped."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sumo_grid.integrity import sha256_file
from sumo_grid.signals import EXIT_CODE

TERMINATED = "terminated (SIGTERM): finished stages are kept; rerun the same command to resume"


def children(pid: int) -> list[int]:
    """The live child processes of ``pid`` (from /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def alive(pid: int) -> bool:
    """Whether process ``pid`` still runs (a zombie waiting to be reaped does not)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def shared_memory_of(pid: int) -> set[str]:
    """The POSIX shared-memory blocks process ``pid`` has mapped."""
    try:
        maps = Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return set()
    return {line.split()[-1] for line in maps.splitlines() if "/dev/shm/" in line}


LADDER_TERMINATED = ("terminated (SIGTERM): finished rungs and stages are kept; rerun the "
                     "same command to resume")


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to see the workers")
@pytest.mark.parametrize("command", ["run", "ladder"])
def test_sigterm_ends_a_run_as_ctrl_c_does(tmp_path, command):
    """A run, or the budget ladder running its base run, ends on SIGTERM as on Ctrl-C."""
    cmd = [sys.executable, "-m", "sumo_grid.run", "scenario=4lane", "budget=tiny",
           "stages=[rollout,ippo]", f"out={tmp_path / 'run'}", "progress=false"]
    if command == "ladder":
        cmd = [sys.executable, "-m", "sumo_grid.analysis.budget_ladder", "--scenario",
               "4lane", "--axes", "finetune", "--rungs", "1,2", "--base",
               str(tmp_path / "run"), "--ladder-dir", str(tmp_path / "ladder"), "--out",
               str(tmp_path / "page.md"), "budget=tiny", "progress=false"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        for line in proc.stdout:
            if "[ippo] running" in line:
                break
        # The IPPO pool's two environment workers, with the pool's shared memory mapped.
        deadline, blocks = time.monotonic() + 120, set()
        while time.monotonic() < deadline and not blocks:
            blocks = set().union(*(shared_memory_of(c) for c in children(proc.pid)), set())
            time.sleep(0.2)
        assert blocks, "the IPPO pool's workers did not start"
        workers = children(proc.pid)
        time.sleep(1.0)  # mid-training
        os.kill(proc.pid, signal.SIGTERM)  # the run's process alone, as a scheduler may
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == EXIT_CODE == 143
    assert err.strip().splitlines()[-1] == (TERMINATED if command == "run"
                                            else LADDER_TERMINATED)
    for noise in ("Traceback", "BrokenPipeError", "leaked", "Error"):
        assert noise not in err, err
    assert not any(Path(b).exists() for b in blocks), "shared memory left behind"
    deadline = time.monotonic() + 15  # the resource tracker ends once it has cleaned up
    while time.monotonic() < deadline and any(alive(w) for w in workers):
        time.sleep(0.2)
    assert not [w for w in workers if alive(w)], "workers left running"
    assert (tmp_path / "run" / "rollout" / "fingerprint").is_file()  # finished stage kept


def _mount_tmpfs(where: Path, size: str) -> str | None:
    """Mount a tmpfs of ``size`` at ``where``; the reason when this process cannot."""
    if shutil.which("mount") is None or os.geteuid() != 0:
        return "mounting a small tmpfs needs root and mount(8)"
    where.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                          capture_output=True, text=True, check=False)
    return None if done.returncode == 0 else f"cannot mount a tmpfs: {done.stderr.strip()}"


@pytest.mark.expensive
def test_a_full_disk_names_the_file_and_the_same_command_resumes(tiny_run, tmp_path):
    disk = tmp_path / "disk"
    why = _mount_tmpfs(disk, "400k")  # room for the rollout, not for IPPO's training
    if why:
        pytest.skip(why)
    try:
        out = disk / "run"
        cmd = [sys.executable, "-m", "sumo_grid.run", "scenario=4lane", "simulator=sumo",
               "budget=tiny", "stages=[rollout,ippo]", f"out={out}", "progress=false"]
        full = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=900)
        assert full.returncode == 2
        line = full.stderr.strip().splitlines()[-1]
        assert line.startswith(f"error: {out}/") and "no space left on the device" in line
        assert "Fix: free space" in line and "Traceback" not in full.stderr
        assert "SafetensorError" not in line and "enforce fail" not in line
        assert (out / "rollout" / "fingerprint").is_file()
        assert not list(out.rglob(".*.partial")), "a partial file was left on the full disk"
        # Space freed: the same command finishes, with the uninterrupted run's weights.
        subprocess.run(["mount", "-o", "remount,size=256m", str(disk)], check=True)
        again = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=900)
        assert again.returncode == 0, again.stderr[-2000:]
        assert "[rollout] up to date" in again.stdout
        weights = sorted((out / "ippo" / "policies").rglob("*.safetensors"))
        assert weights
        for w in weights:
            reference = tiny_run[0] / w.relative_to(out)
            assert sha256_file(w) == sha256_file(reference), w.name
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)
