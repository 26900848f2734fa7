"""Every file a command writes goes through one check before the work (cli.common.check_out_file /
check_out_dir: suffix in any case, the folder, a try at creating it) and one guard around the
write (cli.common.writing): an unwritable or full target, a folder that is a file, a NUL or an
over-long name is one line ``qadasim <cmd>: error: <flag> …`` with the system's reason, exit code
2; a suffix in capitals writes that file; a --plot without a known suffix is refused before any
work (issue 23.3)."""
import os

import numpy as np
import pytest

from robustkit import assert_one_line_error
from test_probe_files import FLAGS, _probes

POSE = ["--pose", 0.3, 0.2, 0, 0, 0, 30]
EST = ["estimate", "aparicio2021", *POSE, "--realizations", 2]
SYS = "/sys/qadasim-test"
needs_sys = pytest.mark.skipif(not os.path.isdir("/sys"), reason="no /sys")
needs_full = pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full")


@pytest.fixture
def work(tmp_path, monkeypatch):
    """A folder with a file ``afile``, an image-points CSV, and links ``full.*`` to /dev/full (a disk
    that is always full); the working directory."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    (tmp_path / "img.csv").write_text("pose_id,led,x_r,y_r\np,L1,0.001,0\np,L2,0,0.001\np,L3,-0.001,0\n"
                                      "p,L4,0,-0.001\n")
    if os.path.exists("/dev/full"):
        for s in ("json", "npz", "mat", "h5", "csv", "png", "pdf"):
            (tmp_path / f"full.{s}").symlink_to("/dev/full")
    return tmp_path


def _files(d):
    return sorted(p.name for p in d.iterdir())


# ------------------------------------------------------------------ render --out
@needs_sys
@pytest.mark.parametrize("suffix", [".json", ".npz", ".mat", ".h5"])
def test_render_out_under_sys(work, cli, suffix):
    assert_one_line_error(cli("render", "aparicio2021", *POSE, "--out", SYS + suffix), "render", "--out",
                          SYS + suffix, "cannot write")


@needs_full
@pytest.mark.parametrize("suffix", [".json", ".npz", ".mat", ".h5"])
def test_render_out_to_a_full_disk(work, cli, suffix):
    assert_one_line_error(cli("render", "aparicio2021", *POSE, "--out", f"full{suffix}"), "render",
                          f"--out full{suffix}", "No space left on device")


@pytest.mark.parametrize("out, needles", [
    ("afile/r.json", ["'afile' is a file, not a folder"]),
    ("missing/r.json", ["folder 'missing' does not exist"]),
    ("x" * 300 + ".json", ["cannot write", "File name too long"]),
    ("a\x00b.json", ["NUL"]),
    ("r.txt", ["unknown format '.txt'", ".json", ".npz"]),
    ("r", ["has no suffix", ".json"]),
])
def test_render_out_refused_before_the_work(work, cli, out, needles):
    assert_one_line_error(cli("render", "aparicio2021", *POSE, "--out", out), "render", "--out", *needles)
    assert not any(n.startswith(("r.", "x", "a\x00")) for n in _files(work))


@pytest.mark.parametrize("name", ["r.NPZ", "r.Json", "r.MAT", "r.H5"])
def test_render_out_suffix_in_any_case_writes_that_file(work, cli, name):
    code, out, err = cli("render", "aparicio2021", *POSE, "--out", name)
    assert code == 0, err
    assert (work / name).is_file() and (work / name).stat().st_size > 0
    assert not [n for n in _files(work) if n.startswith("r.") and n != name]     # not r.NPZ.npz
    if name == "r.NPZ":
        with np.load(work / name) as z:
            assert z["power_w"].shape[0] == 1


# ------------------------------------------------------------------ solve --out
@needs_sys
def test_solve_out_under_sys(work, cli):
    assert_one_line_error(cli("solve", "aparicio2021", "--image-points", "img.csv", "--out", SYS + ".csv"),
                          "solve", "--out", "cannot write")


@needs_full
def test_solve_out_to_a_full_disk(work, cli):
    assert_one_line_error(cli("solve", "aparicio2021", "--image-points", "img.csv", "--out", "full.csv"),
                          "solve", "--out full.csv", "No space left on device")


def test_solve_out_in_a_file(work, cli):
    assert_one_line_error(cli("solve", "aparicio2021", "--image-points", "img.csv", "--out", "afile/p.csv"),
                          "solve", "--out", "is a file")


# ------------------------------------------------------------------ estimate --plot
@pytest.mark.parametrize("plot, needles", [
    ("name", ["--plot name: has no suffix", ".png", ".pdf", ".svg"]),
    ("x.xyz", ["--plot x.xyz: unknown format '.xyz'", ".png"]),
    ("afile/x.png", ["--plot", "is a file"]),
])
def test_estimate_plot_refused_before_the_work(work, cli, plot, needles, monkeypatch):
    import qadasim.pipeline

    monkeypatch.setattr(qadasim.pipeline, "estimate", lambda *a, **k: pytest.fail("the work started"))
    assert_one_line_error(cli(*EST, "--plot", plot), "estimate", *needles)
    assert _files(work) == sorted(["afile", "img.csv", *[n for n in _files(work) if n.startswith("full.")]])


@needs_sys
def test_estimate_plot_under_sys(work, cli):
    assert_one_line_error(cli(*EST, "--plot", SYS + ".png"), "estimate", "--plot", "cannot write")


@needs_full
def test_estimate_plot_to_a_full_disk(work, cli):
    assert_one_line_error(cli(*EST, "--plot", "full.png"), "estimate", "--plot full.png", "No space left on device")


def test_estimate_plot_suffix_in_any_case(work, cli):
    code, _, err = cli(*EST, "--plot", "Acq.PNG", "--json")
    assert code == 0, err
    assert (work / "Acq.PNG").read_bytes()[:4] == b"\x89PNG" and not (work / "Acq.PNG.png").exists()


# ------------------------------------------------------------------ channel --out DIR
@pytest.mark.parametrize("out, needles", [
    ("afile", ["'afile' exists and is not a directory"]),
    ("afile/sub", ["is a file", "cannot be made a folder"]),
    ("d/" + "x" * 300, ["cannot write there", "File name too long"]),
    ("a\x00b", ["NUL"]),
])
def test_channel_out_refused_before_the_work(work, cli, out, needles):
    before = _files(work)
    assert_one_line_error(cli("channel", "aparicio2021", "--step", 0.5, "--out", out), "channel", "--out", *needles)
    assert _files(work) == before                        # the folders made for the try are gone


@needs_sys
def test_channel_out_under_sys(work, cli):
    assert_one_line_error(cli("channel", "aparicio2021", "--step", 0.5, "--out", SYS), "channel", "--out", SYS,
                          "cannot write there")


@needs_full
def test_channel_write_failure_is_one_line(work, cli):
    (work / "ch").mkdir()
    (work / "ch" / "channel.npz").symlink_to("/dev/full")
    assert_one_line_error(cli("channel", "aparicio2021", "--step", 0.5, "--out", "ch"), "channel", "--out ch",
                          "No space left on device")


# ------------------------------------------------------------------ probes build --out
@pytest.fixture
def fake_build(monkeypatch):
    """The probe builder stands in (no ray tracer)."""
    monkeypatch.setattr("qadasim.engines.probes.build", lambda scene, opts, heights, identity=None: _probes(scene))


@needs_sys
def test_probes_build_out_under_sys(work, cli, fake_build):
    assert_one_line_error(cli("probes", "build", "aparicio2021-room", *FLAGS, "--out", SYS + ".npz"),
                          "probes", "--out", "cannot write")


def test_probes_build_out_in_a_file(work, cli, fake_build):
    assert_one_line_error(cli("probes", "build", "aparicio2021-room", *FLAGS, "--out", "afile/p.npz"),
                          "probes", "--out", "is a file")


def test_probes_build_out_on_a_full_disk_leaves_nothing(work, cli, fake_build, monkeypatch):
    def full(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("qadasim.engines.probes.np.savez_compressed", full)
    before = _files(work)
    assert_one_line_error(cli("probes", "build", "aparicio2021-room", *FLAGS, "--out", "p.NPZ"),
                          "probes", "--out p.NPZ", "No space left on device")
    assert _files(work) == before                        # no temporary file left behind


def test_probes_build_out_suffix_in_any_case(work, cli, fake_build):
    code, _, err = cli("probes", "build", "aparicio2021-room", *FLAGS, "--out", "P.NPZ", "-q")
    assert code == 0, err
    assert "P.NPZ" in _files(work) and not [n for n in _files(work) if n.startswith("P.") and n != "P.NPZ"]
    code, out, _ = cli("probes", "info", "P.NPZ")
    assert code == 0


# ------------------------------------------------------------------ folder outputs: a failed write
def _full(*a, **k):
    raise OSError(28, "No space left on device")


@pytest.mark.parametrize("argv, run, write", [
    (["validate", "aparicio2021", "--quick"], "qadasim.analysis.validate.run_validation",
     "qadasim.report.validate.write_validation"),
    (["twin", "aparicio2021-experiment-room", "--quick"], "qadasim.analysis.twin.run_twin",
     "qadasim.report.twin.write_twin"),
    (["reproduce", "aparicio2021", "--quick"], "qadasim.study.reproduce.run_reproduce",
     "qadasim.report.reproduce.write_reproduce"),
])
def test_a_failed_write_into_the_out_folder_is_one_line(work, cli, monkeypatch, argv, run, write):
    """The work stands in; the writer meets a full disk: one line naming --out and the reason."""
    monkeypatch.setattr(run, lambda *a, **k: object())
    monkeypatch.setattr(write, _full)
    assert_one_line_error(cli(*argv, "--out", "o", "-q"), argv[0], "--out o", "No space left on device")
