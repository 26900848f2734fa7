"""Studies carry the SNR reference and report the front end: gain, difference gain, ADC utilisation."""
import numpy as np

from qadasim.seeds import derive_seed
import pyarrow.parquet as pq
import pytest

from qadasim.config import bundled
from qadasim.study import load_study, run_study

TINY = """
name = "tiny-ref"
scene = "aparicio2021"
realizations = 3
algorithms = ["ippe"]
seed = 3
chunk_poses = 10

[poses]
grid = {{ x_m = [-1.0, 1.0], y_m = [-1.0, 1.0], step_m = 1.0, z_m = 0.0 }}
gamma_deg = [0.0]

[noise]
mode = "snr"
snr_db = [10.0]
{extra}
"""


def test_every_bundled_study_loads():
    names = sorted(p.stem for p in bundled("studies").glob("*.toml"))
    assert "aparicio2021-table2" in names
    for n in names:
        st, scene, _, _ = load_study(n)
        assert len(st.all_poses()) > 0


def test_snr_reference_and_front_end_columns(tmp_path):
    tables = {}
    for ref in ("sum", "measured"):
        f = tmp_path / f"{ref}.toml"
        f.write_text(TINY.format(extra=f'snr_reference = "{ref}"'))
        t = pq.read_table(run_study(f, tmp_path / ref)).to_pydict()
        tables[ref] = t
        g = np.asarray(t["gain_v_per_a"])
        assert np.all(g == g[0]) and 1e6 < g[0] < 1e8
        assert np.all(np.asarray(t["adc_utilisation"]) <= 0.8 + 1e-9) and not any(t["clipped"])
        assert np.all(np.asarray(t["difference_gain"]) > 1)
    # the same noise seeds, another definition: other errors
    assert not np.allclose(tables["sum"]["err_x_m"], tables["measured"]["err_x_m"], equal_nan=True)
    f = tmp_path / "bad.toml"
    f.write_text(TINY.format(extra='snr_reference = "peak"'))
    with pytest.raises(Exception, match="snr_reference"):
        load_study(f)


def test_a_room_model_study_builds_its_model_once_and_matches_the_pipeline(tmp_path, monkeypatch):
    """A study with ``room_model`` (here free space: the fit on the direct light alone) builds the
    model once for all its chunks, and its rows are the pipeline's room-aware estimates."""
    import qadasim.study.sweep as sw
    from qadasim import load_scene
    from qadasim.pipeline import estimate

    calls = []
    real = sw.room_model
    monkeypatch.setattr(sw, "room_model", lambda *a, **k: calls.append(1) or real(*a, **k))
    sw._ROOM_MODELS.clear()
    f = tmp_path / "rm.toml"
    f.write_text(TINY.format(extra="").replace('seed = 3', 'seed = 3\nroom_model = "aparicio2021"')
                 .replace("chunk_poses = 10", "chunk_poses = 3"))
    t = pq.read_table(run_study(f, tmp_path / "rm")).to_pydict()
    assert len(calls) == 1                                  # 9 poses in 3 chunks, one model
    st, sc, _, _ = load_study(f)
    assert st.n_chunks() == 3
    ref = estimate(sc, st.all_poses(), algorithm="ippe", realizations=3, room_model="aparicio2021",
                   seed=derive_seed(3, 2, 0), snr_db=10.0, noise="snr", pose_ids=np.arange(9))
    np.testing.assert_array_equal(np.asarray(t["ok"]), ref.ok.ravel())
    np.testing.assert_allclose(np.asarray(t["x_m"], float), ref.poses[..., 0].ravel(), equal_nan=True)
