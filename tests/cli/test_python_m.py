"""``python -m curbside`` is the ``curbside`` command."""

import subprocess
import sys


def test_python_m_curbside_prints_the_commands():
    out = subprocess.run([sys.executable, "-m", "curbside", "--help"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "usage: curbside" in out.stdout and "register" in out.stdout


def test_python_m_curbside_refuses_an_unknown_command_without_a_traceback():
    out = subprocess.run([sys.executable, "-m", "curbside", "no-such-command"], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
