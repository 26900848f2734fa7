"""What ``--resume`` trusts (issue 15, groups 1 and 2): the study, the resolved scene, every file the
scene names and the qadasim version. A mismatch is refused with what changed; chunks are reused
only under a matching ``study.json``; a lock keeps a second process off the folder. Bad study
fields are refused before the folder is made."""
import json
import os
import shutil
import socket
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from qadasim.config import REPO_ROOT
from qadasim.study import StudyError, load_study, run_study
from qadasim.study import spec, store, sweep

from robustkit import assert_one_line_error, bundled_scene, to_toml

STUDY = """name = "ident"
scene = "scene.toml"
realizations = {R}
algorithms = ["ippe"]
seed = 3
chunk_poses = 2

[poses]
grid = {{ x_m = [-0.5, 0.5], y_m = [-0.5, 0.5], step_m = 0.5, z_m = 0.0 }}
gamma_deg = [0.0]
"""


def _setup(tmp_path, R=3, pattern=False):
    d = bundled_scene()
    if pattern:
        shutil.copy(REPO_ROOT / "assets" / "patterns" / "lambertian_m1.csv", tmp_path / "pat.csv")
        d["leds"][0]["pattern"] = {"type": "table", "file": "pat.csv"}
    (tmp_path / "scene.toml").write_text(to_toml(d))
    p = tmp_path / "study.toml"
    p.write_text(STUDY.format(R=R))
    return p


def _interrupt(out):
    """What a kill leaves behind: some chunks, no table."""
    (out / "results.parquet").unlink()
    for c in sorted((out / "chunks").glob("c*.parquet"))[2:]:
        c.unlink()


def test_resume_after_a_scene_change_is_refused_with_the_key(tmp_path):
    p = _setup(tmp_path)
    out = tmp_path / "o"
    ref = pq.read_table(run_study(p, out))
    _interrupt(out)
    d = bundled_scene()
    d["receiver"]["aperture"]["height_mm"] = 3.0
    (tmp_path / "scene.toml").write_text(to_toml(d))
    with pytest.raises(StudyError, match=r"the scene changed \(receiver\.aperture\.height_mm: 2\.55 → 3\.0\)"):
        run_study(p, out, resume=True)
    d["receiver"]["aperture"]["height_mm"] = 2.55                  # put it back: the resume completes
    (tmp_path / "scene.toml").write_text(to_toml(d))
    assert pq.read_table(run_study(p, out, resume=True)).equals(ref)   # bitwise the uninterrupted run


def test_resume_after_a_referenced_file_changed(tmp_path):
    p = _setup(tmp_path, pattern=True)
    out = tmp_path / "o"
    run_study(p, out)
    _interrupt(out)
    f = tmp_path / "pat.csv"
    f.write_text(f.read_text().replace("0.9998476952", "0.9998"))
    with pytest.raises(StudyError, match=r"file .*pat\.csv changed"):
        run_study(p, out, resume=True)


def test_resume_after_a_version_change(tmp_path, monkeypatch):
    p = _setup(tmp_path)
    out = tmp_path / "o"
    run_study(p, out)
    _interrupt(out)
    monkeypatch.setattr(spec, "__version__", "9.9.9")
    with pytest.raises(StudyError, match="qadasim version 0.1.0 → 9.9.9"):
        run_study(p, out, resume=True)


def test_chunks_without_study_json_are_never_reused(tmp_path, cli):
    p = _setup(tmp_path, R=3)
    out = tmp_path / "o"
    run_study(p, out)
    (out / "study.json").unlink()
    (out / "results.parquet").unlink()
    p.write_text(STUDY.format(R=5))                    # the case: other realizations, same folder
    for resume in ([], ["--resume"]):
        assert_one_line_error(cli("study", p, "--out", out, *resume), "study", "no study.json")
    assert not (out / "results.parquet").exists()
    shutil.rmtree(out / "chunks")                      # an empty folder (or one with an empty chunks/) is fine
    (out / "chunks").mkdir()
    assert cli("study", p, "--out", out)[0] == 0
    assert pq.read_table(out / "results.parquet").num_rows == 9 * 5


def test_corrupt_study_json(tmp_path, cli):
    p = _setup(tmp_path)
    out = tmp_path / "o"
    run_study(p, out)
    (out / "study.json").write_text("{ not json")
    assert_one_line_error(cli("study", p, "--out", out, "--resume"), "study", "study.json", "corrupt")
    (out / "study.json").write_text("[1, 2]")
    assert_one_line_error(cli("study", p, "--out", out, "--resume"), "study", "not a qadasim study manifest")


def test_a_live_lock_is_refused_naming_its_holder(tmp_path, cli):
    p = _setup(tmp_path)
    out = tmp_path / "o"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (out / ".lock").write_text(json.dumps({"pid": holder.pid, "host": socket.gethostname(),
                                               "started": "2026-01-01T00:00:00"}))
        assert_one_line_error(cli("study", p, "--out", out), "study", f"pid {holder.pid}", socket.gethostname(),
                              "2026-01-01T00:00:00")
        assert not (out / "study.json").exists()
        (out / ".lock").write_text(json.dumps({"pid": 1, "host": "elsewhere", "started": "x"}))
        assert_one_line_error(cli("study", p, "--out", out), "study", "on elsewhere")   # another host: kept
    finally:
        holder.kill()
        holder.wait()
    # the holder is gone: its stale lock is taken over with a warning, and released at the end
    (out / ".lock").write_text(json.dumps({"pid": holder.pid, "host": socket.gethostname(), "started": "t0"}))
    code, _, err = cli("study", p, "--out", out)
    assert code == 0 and "stale lock" in err and f"pid {holder.pid}" in err
    assert not (out / ".lock").exists()


def test_the_lock_is_released_after_a_failure(tmp_path, monkeypatch):
    p = _setup(tmp_path)
    out = tmp_path / "o"

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep, "run_chunk", boom)
    with pytest.raises(KeyboardInterrupt):
        run_study(p, out)
    assert not (out / store.LOCK).exists()


def test_two_processes_on_one_folder(tmp_path):
    """The second process started on a folder in use stops at once and names the first."""
    p = _setup(tmp_path, R=200)
    out = tmp_path / "o"
    store.acquire_lock(out)                              # this process is the first
    try:
        r = subprocess.run([sys.executable, "-m", "qadasim.cli", "study", str(p), "--out", str(out)],
                           capture_output=True, text=True, timeout=120, env=dict(os.environ))
        assert r.returncode == 2 and f"pid {os.getpid()}" in r.stderr and r.stderr.count("\n") == 1
        assert not (out / "chunks").exists()
    finally:
        store.release_lock(out)


# ------------------------------------------------------------------ bad study fields, before the folder
@pytest.mark.parametrize("old, new, needle", [
    ("gamma_deg = [0.0]", "gamma_deg = [0.0, nan]", "poses.gamma_deg"),
    ("gamma_deg = [0.0]", "gamma_deg = []", "poses.gamma_deg"),
    ("gamma_deg = [0.0]", "gamma_deg = { start = 240.0, stop = 0.0, step = 120.0 }", "poses.gamma_deg"),
    ("gamma_deg = [0.0]", "gamma_deg = { start = 0.0, stop = 360.0, step = 1e-6 }", "poses.gamma_deg"),
    ("x_m = [-0.5, 0.5]", "x_m = [0.5, -0.5]", "poses.grid.x_m"),                       # reversed grid
    ("step_m = 0.5", "step_m = 1e-6", "poses.grid.step_m"),                             # 1e12 poses
    ("step_m = 0.5", "step_m = nan", "poses.grid.step_m"),
    ("realizations = 3", "realizations = 2.5", "realizations"),
    ("realizations = 3", "realizations = true", "realizations"),
    ('algorithms = ["ippe"]', 'algorithms = ["ippe"]\n[noise]\nsnr_db = [10.0, inf]', "noise.snr_db"),
    ('algorithms = ["ippe"]', 'algorithms = ["ippe"]\n[[perturbations]]\nled = "L1"\nsigma_m = nan',
     "perturbations[0].sigma_m"),
])
def test_bad_study_fields(tmp_path, cli, old, new, needle):
    p = _setup(tmp_path)
    p.write_text(p.read_text().replace(old, new))
    out = tmp_path / "o"
    assert_one_line_error(cli("study", p, "--out", out), "study", needle)
    assert not out.exists()


def test_bad_points(tmp_path, cli):
    p = _setup(tmp_path)
    p.write_text(p.read_text().replace("grid = {", "# grid = {") + "points_m = [[0.0, nan, 0.0]]\n")
    assert_one_line_error(cli("study", p, "--out", tmp_path / "o"), "study", "poses.points_m[0][1]")


def test_photodiode_study(tmp_path, cli):
    p = _setup(tmp_path)
    d = bundled_scene()
    d["receiver"] = {"type": "photodiode"}
    (tmp_path / "scene.toml").write_text(to_toml(d))
    assert_one_line_error(cli("study", p, "--out", tmp_path / "o"), "study", "photodiode")


def test_unreachable_scheduler_before_the_folder(tmp_path, cli, monkeypatch):
    monkeypatch.setattr(sweep, "CONNECT_TIMEOUT_S", 0.5)
    p = _setup(tmp_path)
    out = tmp_path / "o"
    assert_one_line_error(cli("study", p, "--out", out, "--scheduler", "tcp://127.0.0.1:9"), "study", "--scheduler")
    assert not out.exists()


def test_memory_of_the_table_is_checked(tmp_path, cli, monkeypatch):
    monkeypatch.setenv("QADASIM_MEMORY_BYTES", "1000")
    p = _setup(tmp_path)
    assert_one_line_error(cli("study", p, "--out", tmp_path / "o"), "study", "memory", "realizations")
    assert not (tmp_path / "o").exists()


def test_identity_parts():
    st, scene, _, _ = load_study(REPO_ROOT / "scenes" / "studies" / "quick.toml")
    a = spec.identity(st, scene)
    assert set(a["parts"]) == {"study", "scene", "files", "qadasim"} and a["parts"]["files"] == {}
    b = spec.identity(st.model_copy(update={"seed": 1}), scene)
    assert a["fingerprint"] != b["fingerprint"] and spec.what_changed(a, b).startswith("the study changed (seed")
    assert spec.what_changed(a, a) == "" and len(a["fingerprint"]) == 16


def _without_metadata(t):
    return t.replace_schema_metadata(None)


def test_resume_checks_chunks_by_content(tmp_path, cli):
    """Issue 23: a chunk file copied over another, one damaged in its middle and one of another
    study are each discarded on resume (one warning line) and computed again: the table equals an
    uninterrupted run's row for row, every pose exactly as often as it should be, no traceback."""
    p = _setup(tmp_path, R=2)                             # 9 poses in 5 chunks
    ref = pq.read_table(run_study(p, tmp_path / "ref"))
    out = tmp_path / "run"
    run_study(p, out)
    other = tmp_path / "other.toml"                       # the same grid under another seed: another study
    other.write_text(p.read_text().replace("seed = 3", "seed = 4"))
    run_study(other, tmp_path / "o")
    (out / "results.parquet").unlink()
    ch = out / "chunks"
    shutil.copy(ch / "c00001.parquet", ch / "c00002.parquet")           # a copy of another chunk
    b = bytearray((ch / "c00003.parquet").read_bytes())                 # bytes flipped in the middle
    mid = len(b) // 2
    b[mid - 8:mid + 8] = bytes(x ^ 0xFF for x in b[mid - 8:mid + 8])
    (ch / "c00003.parquet").write_bytes(bytes(b))
    shutil.copy(tmp_path / "o" / "chunks" / "c00004.parquet", ch / "c00004.parquet")   # of another study
    before = (ch / "c00000.parquet").stat().st_mtime_ns
    rc, stdout, err = cli("study", p, "--out", out, "--resume", "-q")
    assert rc == 0, err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if "chunk" in ln]
    assert len(lines) == 1 and lines[0].startswith("qadasim study: warning: 3 chunk files"), err
    for needle in ("c00002.parquet (a copy of chunk 1)", "c00003.parquet", "c00004.parquet (of another study)"):
        assert needle in lines[0], lines[0]
    assert (ch / "c00000.parquet").stat().st_mtime_ns == before          # a good chunk is kept
    got = pq.read_table(out / "results.parquet")
    assert _without_metadata(got).equals(_without_metadata(ref))
    ids, counts = np.unique(got.column("pose_id").to_numpy(), return_counts=True)
    assert list(ids) == list(range(9)) and set(counts) == {2}           # R = 2 realizations, one algorithm


def test_chunk_digest_survives_parquet(tmp_path):
    cols = {"pose_id": np.arange(4), "x_m": np.array([0.1, np.nan, 2.0, -0.0]), "ok": np.array([1, 0, 1, 1], bool),
            "reason": np.array(["", "x", "é", ""])}
    path = store.write_chunk(tmp_path, 0, cols, "fp")
    assert store.finished_chunks(tmp_path, "fp", 1) == {0}
    t = pq.read_table(path)
    assert t.schema.metadata[b"qadasim_sha256"].decode() == store.table_digest(t)
