"""Ctrl-C ends any command with one line ``qadasim <cmd>: interrupted`` on stderr, exit code 130,
no traceback and no result on stdout (issue 23.12): a ray-traced render interrupted during its
launches prints no result with every LED ok, a design no traceback."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow          # subprocesses run until interrupted: CI runs them

ROOT = Path(__file__).resolve().parents[2]


def _cpu_s(pid: int) -> float:
    """CPU time [s] of process ``pid`` (user + system, from /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _interrupt(argv, cpu_s: float):
    """Run ``qadasim argv``, send SIGINT once it has spent ``cpu_s`` of CPU (its imports done, its
    work under way), and return (rc, stdout, stderr)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    # Ctrl-C as a terminal sends it: SIGINT with its default action (a child started from a background
    # job inherits SIGINT ignored, and Python then never raises)
    proc = subprocess.Popen([sys.executable, "-m", "qadasim.cli", *map(str, argv)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    t0 = time.time()
    try:
        while proc.poll() is None and _cpu_s(proc.pid) < cpu_s and time.time() - t0 < 100:
            time.sleep(0.05)
    except (FileNotFoundError, ProcessLookupError):
        pass
    if proc.poll() is not None:
        pytest.fail(f"the command ended (rc {proc.returncode}) before it could be interrupted: "
                    f"{proc.stderr.read()[-2000:]}")
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=100)
    return proc.returncode, out, err


def _assert_interrupted(cmd, rc, out, err):
    assert rc == 130, (rc, err[-2000:])
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-2000:]
    assert err.strip().splitlines() == [f"qadasim {cmd}: interrupted"], err[-2000:]
    assert out == "", out[-2000:]       # no result (a render's "L1 ok …" lines) printed


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads the child's CPU time from /proc")
def test_ctrl_c_during_design(tmp_path):
    rc, out, err = _interrupt(["design", "aparicio2021", "--vary", "aperture.side=1..3mm", "--steps", 41,
                               "--out", tmp_path / "d", "-q"], cpu_s=3.0)
    _assert_interrupted("design", rc, out, err)


@pytest.mark.raytrace
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads the child's CPU time from /proc")
def test_ctrl_c_during_raytraced_render(backend):
    # the multipath launches of two poses with 4·10⁶ paths each: tens of seconds of tracing
    rc, out, err = _interrupt(["render", "office", "--engine", "raytrace", "--pose", 1, 1, 0.8, 0, 0, 0,
                               "--pose", 2, 2, 0.8, 0, 0, 0, "--paths", 4_000_000, "-q"], cpu_s=5.0)
    _assert_interrupted("render", rc, out, err)


def test_keyboard_interrupt_in_main_is_one_line(monkeypatch, capsys):
    """The entry itself, whatever raises it: the command's handler, its imports or its printing."""
    from qadasim import cli
    from qadasim.cli import render as render_cli

    def interrupted(args):
        raise KeyboardInterrupt
    monkeypatch.setattr(render_cli, "cmd_render", interrupted)
    assert cli.main(["render", "office", "--pose", "1", "1", "0.8", "0", "0", "0"]) == 130
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err == "qadasim render: interrupted\n"
