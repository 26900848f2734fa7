"""Studies: validation before work, bitwise reproducibility across workers, kill -9 and resume."""
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from qadasim.study import StudyError, load_study, run_study
from qadasim.report.study import write_report

TINY = """
name = "tiny"
scene = "aparicio2021"
realizations = {R}
algorithms = ["ippe", "epnp"]
seed = 7
chunk_poses = {C}

[poses]
grid = {{ x_m = [-1.0, 1.0], y_m = [-1.0, 1.0], step_m = {step}, z_m = 0.0 }}
gamma_deg = [0.0, 120.0]

[noise]
mode = "snr"
snr_db = [10.0]

[[perturbations]]
kind = "led_position"
led = "L2"
sigma_m = 0.01
"""


def _write(tmp_path, name="tiny.toml", R=4, C=5, step=1.0, **subs):
    p = tmp_path / name
    text = TINY.format(R=R, C=C, step=step)
    for k, v in subs.items():
        text = text.replace(k, v)
    p.write_text(textwrap.dedent(text))
    return p


def _table(d):
    return pq.read_table(d / "results.parquet")


@pytest.mark.parametrize("old, new, needle", [
    ('algorithms = ["ippe", "epnp"]', 'algorithms = ["ippe", "magic"]', "algorithms"),
    ('scene = "aparicio2021"', 'scene = "nope"', "scene"),
    ('led = "L2"', 'led = "L7"', "perturbations[0].led"),
    ("realizations = 4", "realizations = 0", "realizations"),
    ("[poses]", "[poses]\nstep = 3", "poses.step"),
    ('mode = "snr"', 'mode = "loud"', "noise.mode"),
])
def test_bad_study_names_key(tmp_path, old, new, needle):
    p = _write(tmp_path, **{old: new})
    with pytest.raises(StudyError) as e:
        load_study(p)
    assert needle in str(e.value), str(e.value)


def test_table_shape_and_truth(tmp_path):
    p = _write(tmp_path)
    out = tmp_path / "run"
    run_study(p, out)
    t = _table(out)
    st, *_ = load_study(p)
    n_poses = len(st.all_poses())
    assert t.num_rows == n_poses * 4 * 2            # poses × realizations × algorithms
    md = pq.read_schema(out / "results.parquet").metadata
    assert b"study_toml" in md and b"scene" in md and b"qadasim_version" in md and md[b"seed"] == b"7"
    c = t.to_pydict()
    ok = np.array(c["ok"])
    assert ok.mean() > 0.9
    err = np.array(c["x_m"])[ok] - np.array(c["x_true_m"])[ok]
    np.testing.assert_allclose(err, np.array(c["err_x_m"])[ok], atol=1e-12)
    files = write_report(out)
    names = {f.name for f in files}
    assert {"index.html", "summary.json", "summary.md", "heatmap_z.svg", "cdf_epnp.svg"} <= names


def test_existing_dir_needs_resume(tmp_path):
    p = _write(tmp_path)
    run_study(p, tmp_path / "run")
    with pytest.raises(StudyError, match="--resume"):
        run_study(p, tmp_path / "run")
    q = _write(tmp_path, "other.toml", R=5)
    with pytest.raises(StudyError, match="different settings"):
        run_study(q, tmp_path / "run", resume=True)


@pytest.mark.slow
def test_workers_1_vs_2_bitwise(tmp_path):
    p = _write(tmp_path, C=3)
    run_study(p, tmp_path / "w1", workers=1)
    run_study(p, tmp_path / "w2", workers=2)      # a real Dask LocalCluster
    assert _table(tmp_path / "w1").equals(_table(tmp_path / "w2"))


@pytest.mark.slow
def test_kill_and_resume(tmp_path):
    p = _write(tmp_path, R=20, C=2, step=0.25)      # 81 points × 2 γ in 81 chunks
    ref = tmp_path / "ref"
    run_study(p, ref)
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "qadasim.cli", "study", str(p), "--out", str(out)],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    chunks = out / "chunks"
    t0 = time.time()
    while time.time() - t0 < 120:
        if chunks.is_dir() and len(list(chunks.glob("c*.parquet"))) >= 3:
            break
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "results.parquet").exists(), "the run finished before it could be killed"
    n_before = len(list(chunks.glob("c*.parquet")))
    assert 3 <= n_before < 81
    before = {f.name: f.stat().st_mtime_ns for f in chunks.glob("c*.parquet")}
    run_study(p, out, resume=True)
    after = {f.name: f.stat().st_mtime_ns for f in chunks.glob("c*.parquet")}
    assert all(after[k] == v for k, v in before.items())   # finished chunks are not redone
    # nothing lost, nothing duplicated (NaN-aware: refused poses have NaN errors, and NaN ≠ NaN in Arrow)
    pd.testing.assert_frame_equal(_table(out).to_pandas(), _table(ref).to_pandas())


@pytest.mark.slow
def test_ctrl_c_keeps_finished_chunks(tmp_path):
    # 221 chunks: long enough that a loaded machine cannot finish it between the poll and the signal
    p = _write(tmp_path, R=20, C=2, step=0.1)
    out = tmp_path / "int"
    # Ctrl-C as a terminal sends it: SIGINT with its default action (a test run started in the
    # background of a non-interactive shell inherits SIGINT ignored, and Python then never raises)
    proc = subprocess.Popen([sys.executable, "-m", "qadasim.cli", "study", str(p), "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    t0 = time.time()
    while time.time() - t0 < 120 and len(list((out / "chunks").glob("c*.parquet"))) < 2:
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "--resume" in err
    assert len(list((out / "chunks").glob("c*.parquet"))) >= 2   # a stray *.tmp is discarded on resume
