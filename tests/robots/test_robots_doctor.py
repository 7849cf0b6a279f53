"""`compservo doctor`: with nothing at the address, one line naming what failed, exit 2, within 5 s."""
import subprocess
import sys
import time

import pytest

from executive.cli import main


def test_doctor_on_an_address_with_no_controller_is_one_line_within_five_seconds():
    pytest.importorskip("rtde_receive", reason="ur-rtde is in the `real` extra")
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "executive.cli", "doctor", "--robot", "ur3-real", "--host", "127.0.0.1"],
                       capture_output=True, text=True, timeout=30)
    assert time.monotonic() - t0 < 5.0
    assert p.returncode == 2 and p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("compservo: error: UR controller at 127.0.0.1:"), p.stderr


@pytest.mark.slow
def test_doctor_on_the_simulated_arm_reports_its_parts(capsys):
    assert main(["doctor", "--robot", "ur3"]) == 0
    out = capsys.readouterr().out
    assert "sim: the ur3 in the realistic world, camera 256x256" in out and "calibration:" in out


def test_run_on_the_real_cell_needs_a_bank_and_refuses_simulator_flags(capsys):
    assert main(["run", "shape_sort", "--robot", "ur3-real", "--host", "127.0.0.1"]) == 2
    assert "give the demonstrations with --bank DIR" in capsys.readouterr().err
    assert main(["run", "shape_sort", "--robot", "ur3-real", "--bank", "x", "--objects", "oval,trapeze"]) == 2
    assert "--objects is for the simulator" in capsys.readouterr().err
    assert main(["run", "shape_sort", "--robot", "ur3", "--host", "10.0.0.2"]) == 2
    assert "--host is for the real cell" in capsys.readouterr().err
