"""The command line's output: errors on a line of their own, output that outlives a reader,
and a GUI that fails at once without a display."""

from __future__ import annotations

import subprocess
import sys

import pytest

import sumo_grid


def test_closed_pipe_drops_output_and_the_work_goes_on():
    code = ("import sys\nfrom sumo_grid.console import survive_closed_pipe\n"
            "survive_closed_pipe()\n"
            "for i in range(300000):\n    print(i)\n"
            "sys.stderr.write('finished\\n')\n")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "0"
    proc.stdout.close()  # what `| head -1` does after its line
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert "finished" in err and "BrokenPipe" not in err


def test_error_line_never_shares_a_line_with_a_progress_bar():
    code = ("from tqdm import tqdm\nfrom sumo_grid.console import error_line\n"
            "bar = tqdm(total=10, desc='stage')\nbar.update(3)\nerror_line('error: broken')\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60, check=True)
    lines = [ln.strip() for ln in proc.stderr.replace("\r", "\n").split("\n")]
    assert "error: broken" in lines
    # The bar, still open when the error is reported, is not drawn again after the line.
    assert [ln for ln in lines if ln][-1] == "error: broken", proc.stderr


def test_sumo_gui_without_a_display_fails_at_once(monkeypatch):
    if not sys.platform.startswith("linux"):
        pytest.skip("the display check applies to Linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(RuntimeError, match="needs a display"):  # before SUMO starts
        sumo_grid.make_env("4lane", gui=True)
