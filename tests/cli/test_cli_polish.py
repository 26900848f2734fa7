"""The command line as a new user meets it: help for every argument (units, choices), an example
per subcommand that parses, one name per option, plain numbers, and progress bars with ETA plus
the elapsed time on a terminal (checked under a pseudo-terminal), none with --quiet."""
import argparse
import fcntl
import os
import pty
import select
import shlex
import struct
import subprocess
import sys
import termios
import time

import pytest

from qadasim.cli import build_parser, main
from qadasim.config import REPO_ROOT


def _subparsers():
    ap = build_parser()
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    return ap, sub.choices


def test_every_argument_has_help_units_and_every_command_an_example():
    ap, cmds = _subparsers()
    for name, p in cmds.items():
        assert (p.epilog or "").startswith("examples:"), name
        examples = [l.strip() for l in p.epilog.splitlines()[1:] if l.strip()]
        assert examples, name
        for ex in examples:          # every example is a valid command line
            argv = shlex.split(ex.split(" > ")[0].split(" | ")[0])
            assert argv[0] == "qadasim" and argv[1] == name
            ap.parse_args(argv[1:])
        for a in p._actions:
            if isinstance(a, argparse._HelpAction):
                continue
            assert a.help, f"{name} {a.option_strings or a.dest}: no help"
            if a.type is float:
                assert "[" in a.help, f"{name} {a.option_strings}: a number without its unit"
            if a.choices and not a.option_strings:
                assert all(str(c) in p.format_help() for c in a.choices)


def test_one_name_per_option_across_commands():
    _, cmds = _subparsers()
    flag_of: dict[str, set] = {}
    dest_of: dict[str, set] = {}
    for p in cmds.values():
        for a in p._actions:
            for f in a.option_strings:
                if f.startswith("--"):
                    flag_of.setdefault(a.dest, set()).add(f)
                    dest_of.setdefault(f, set()).add(a.dest)
    assert {d: f for d, f in flag_of.items() if len(f) > 1} == {}
    assert {f: d for f, d in dest_of.items() if len(d) > 1} == {}


def test_render_prints_numbers_plainly(capsys):
    assert main(["render", "aparicio2021", "--pose", "0.3", "0", "0", "0", "0", "30"]) == 0
    out = capsys.readouterr().out
    assert "pose x = 0.3 m" in out and "γ = 30°" in out and "np.float64" not in out and "29.99999" not in out


def _pty_run(argv: list[str], timeout: float = 240) -> str:
    """Run ``python -m qadasim argv`` with stdout and stderr on a pseudo-terminal; its output."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))   # a 120 × 40 terminal
    env = dict(os.environ, COLUMNS="120", PYTHONPATH=str(REPO_ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "qadasim", *argv], stdin=slave, stdout=slave, stderr=slave,
                            env=env, close_fds=True)
    os.close(slave)
    chunks, t0 = [], time.time()
    while True:
        r, _, _ = select.select([master], [], [], 0.5)
        if r:
            try:
                data = os.read(master, 65536)
            except OSError:
                data = b""
            if not data:
                break
            chunks.append(data)
        elif proc.poll() is not None:
            break
        if time.time() - t0 > timeout:
            proc.kill()
            raise AssertionError(f"{argv}: timed out")
    proc.wait()
    os.close(master)
    out = b"".join(chunks).decode("utf-8", "replace")
    assert proc.returncode == 0, out[-3000:]
    return out


STUDY = ('name = "pty"\nscene = "aparicio2021"\nrealizations = 2\nalgorithms = ["ippe"]\nseed = 0\nchunk_poses = 2\n'
         '[poses]\npoints_m = [[0, 0, 0], [0.5, 0.5, 0], [1, 1, 0], [0, 1, 0]]\ngamma_deg = [0]\n'
         '[noise]\nmode = "snr"\nsnr_db = [20.0]\n')


@pytest.mark.parametrize("kind", [pytest.param("design", marks=pytest.mark.slow),
                                  pytest.param("validate", marks=pytest.mark.slow), "study"])
def test_progress_bar_with_eta_on_a_terminal_and_quiet(tmp_path, kind):
    if kind == "design":          # the optics and bound stages only: the bar is what is tested
        argv = ["design", "aparicio2021", "--vary", "aperture.side=2..3mm", "--vary", "aperture.height=2..3mm",
                "--steps", "2", "--quick", "--realizations", "0", "--no-tolerance", "--out", str(tmp_path / "d")]
    elif kind == "validate":
        argv = ["validate", "aparicio2021", "--quick", "--no-raytrace", "--gamma-deg", "0", "--out", str(tmp_path / "v")]
    else:
        (tmp_path / "s.toml").write_text(STUDY)
        argv = ["study", str(tmp_path / "s.toml"), "--out", str(tmp_path / "s")]
    out = _pty_run(argv)
    assert ("ETA" in out) if kind != "study" else ("<" in out and "chunk" in out), out[-2000:]
    assert f"qadasim {kind}: done in" in out
    if kind == "validate":        # --quiet: results only (one command suffices: the flag is shared)
        argv[-1] = str(tmp_path / "q")
        quiet = _pty_run([*argv, "--quiet"])
        assert "ETA" not in quiet and "done in" not in quiet and "%|" not in quiet and "summary.json" in quiet


@pytest.mark.raytrace
def test_raytraced_render_shows_a_progress_bar(tmp_path, backend):
    out = _pty_run(["render", "aparicio2021-room", "--pose", "0.3", "0", "0", "0", "0", "0", "--engine", "raytrace",
                    "--samples", "4096", "--paths", "128", "--bounces", "1"])
    assert "raytrace" in out and "launch" in out and "qadasim render: done in" in out
