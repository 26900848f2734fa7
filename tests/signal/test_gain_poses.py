"""The automatic gain over the poses a call renders (``signal.gain_poses``), and reasons that name
clipping: with the grid at z = 0 and poses at z = 0.75 m the grid's gain clips, and every failure
says so (PnP and the room-aware fit); ``"call"`` sizes R_f over those poses too, so nothing clips
and the ADC's utilisation (computed by the chain, not by the gain) stays within the fill; a study
sizes one gain over all of its poses before its chunks."""
import numpy as np
import pyarrow.parquet as pq
import pytest

import qadasim as q
from qadasim.config import bundled
from qadasim.errors import ResourceError
from qadasim.estimate.roomaware import room_model
from qadasim.pipeline import estimate
from qadasim.signal import measure
from qadasim.signal.gain import MAX_BEYOND, auto_gain, beyond_grid
from qadasim.signal.records import resolve_settings
from qadasim.study import load_study, run_study

TINY = dict(probe_step_m=0.5, directions=32, degree=8, replicas=2)


def _above(n, z=0.75, seed=0):
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(-1, 1, (n, 2)), np.full(n, z), np.zeros((n, 2)), rng.uniform(-np.pi, np.pi, n)]


@pytest.fixture(scope="module")
def scene():
    return q.load_scene("aparicio2021")


def test_call_gain_covers_poses_above_the_grid(scene):
    poses = _above(12)
    old = estimate(scene, poses, realizations=8, seed=0, snr_db=30.0)
    m = old.measurement
    assert m.gain.beyond_grid == 0 and m.adc_utilisation.max() > 1.0 and m.clipped.mean() > 0.5
    lost = ~old.ok & m.clipped
    assert lost.any() and all("clipped" in r for r in old.reason[lost])
    new = estimate(scene.replace("signal.gain_poses", "call"), poses, realizations=8, seed=0, snr_db=30.0)
    n = new.measurement
    assert n.gain.beyond_grid == len(poses) and n.gain.pose[2] == 0.75
    assert n.adc_utilisation.max() <= scene.signal.gain_fill + 1e-9         # noise-free records within the fill
    assert not n.clipped.any()
    # what is lost is lost to geometry (a spot beyond the straddling range), not to the ADC
    assert all("saturated ratio" in r and "clipped" not in r for r in new.reason[~new.ok])
    assert n.gain_v_per_a < m.gain_v_per_a


def test_poses_the_grid_stands_for_keep_the_grid_gain(scene):
    call = scene.replace("signal.gain_poses", "call")
    on = np.c_[scene.grid.points()[::7], np.zeros((len(scene.grid.points()[::7]), 2)),
               np.linspace(0, 6, len(scene.grid.points()[::7]))]
    assert len(beyond_grid(scene, on)) == 0
    r = q.render(scene, on)
    assert measure(r, call, noise="none").gain_v_per_a == measure(r, scene, noise="none").gain_v_per_a
    off = np.array([[0, 0, 0.01, 0, 0, 0], [0, 0, 0, 0.1, 0, 0], [0, 0, 0, 0, 2 * np.pi, 1.0],
                    [1.5, 0, 0, 0, 0, 0], [1.5, 0, 0, 0, 0, 0]])
    np.testing.assert_array_equal(beyond_grid(scene, off), off[[0, 1, 3]][np.lexsort(off[[0, 1, 3]].T[::-1])])
    # the gain keys on its poses: others give another gain, the same ones the cached choice
    s = resolve_settings(call)
    a, b = auto_gain(call, s, over=_above(4)), auto_gain(call, s, over=_above(4, z=0.5))
    assert a.gain_v_per_a != b.gain_v_per_a and auto_gain(call, s, over=_above(4)) is a
    with pytest.raises(ResourceError, match="gain_poses"):
        beyond_grid(scene, _above(MAX_BEYOND + 1))


def test_room_aware_reasons_name_clipping(backend, tmp_path, monkeypatch):
    monkeypatch.setenv("QADASIM_PROBES_DIR", str(tmp_path / "probes"))
    sc = q.load_scene("aparicio2021-room")
    poses = np.array([[0, 0, 0.75, 0, 0, 0], [0.2, -0.1, 0.75, 0, 0, 1.0], [-0.1, 0.2, 0.75, 0, 0, 2.0]])

    rm = room_model(sc, "aparicio2021-room", poses, options=TINY)
    e = estimate(sc, poses, realizations=2, seed=0, snr_db=30.0, room_model=rm)
    m = e.measurement
    assert m.clipped.all() and not e.ok.any()
    assert all(r.startswith("L1 clipped") and r.endswith("; fewer than 3 LEDs detected") for r in e.reason.ravel())


STUDY = """
name = "above"
scene = "scene.toml"
realizations = 2
algorithms = ["ippe"]
seed = 1
chunk_poses = 3

[poses]
points_m = [[0.9, 0.9, 0.75], [0.8, -0.9, 0.75], [-0.9, 0.7, 0.75], [0.0, 0.0, 0.75]]
gamma_deg = [0.0, 90.0]

[noise]
mode = "snr"
snr_db = [30.0]
"""


def test_a_study_sizes_one_gain_over_all_its_poses(tmp_path):
    text = (bundled("scenes") / "aparicio2021.toml").read_text()
    (tmp_path / "scene.toml").write_text(text.replace("[signal]\n", '[signal]\ngain_poses = "call"\n', 1))
    (tmp_path / "s.toml").write_text(STUDY)
    st, sc, _, _ = load_study(tmp_path / "s.toml")
    assert sc.signal.gain_poses == "call" and st.n_chunks() == 3
    t = pq.read_table(run_study(tmp_path / "s.toml", tmp_path / "out")).to_pydict()
    g = np.asarray(t["gain_v_per_a"])
    assert len(g) == 8 * 2 and np.all(g == g[0])
    assert np.all(np.asarray(t["adc_utilisation"]) <= sc.signal.gain_fill + 1e-9) and not any(t["clipped"])
    # the gain of all the study's poses, not of the first chunk's (the centre, the brightest, is in the last)
    allp = st.all_poses()
    assert g[0] == estimate(sc, allp, realizations=1, snr_db=30.0).measurement.gain_v_per_a
    assert g[0] != estimate(sc, allp[:3], realizations=1, snr_db=30.0).measurement.gain_v_per_a


HYBRID = """
name = "two-heights"
scene = "scene.toml"
realizations = 2
algorithms = ["ippe"]
seed = 1
chunk_poses = 2

[poses]
points_m = [[0.5, 0.5, 0.4], [0.0, 0.0, 0.4], [0.5, 0.5, 0.75], [0.0, 0.0, 0.75]]

[engine]
name = "hybrid"
probe_step_m = 0.5
directions = 32
degree = 8
replicas = 2

[noise]
mode = "snr"
snr_db = [30.0]
"""


def test_a_hybrid_study_at_two_heights_gets_one_gain(backend, tmp_path, monkeypatch):
    """The hybrid engine renders the gain's grid at the probe planes: with "call" at the study's
    planes, so that a chunk at 0.4 m and one at 0.75 m get one gain (with the grid's gain, at each
    chunk's own planes, they get two)."""
    monkeypatch.setenv("QADASIM_PROBES_DIR", str(tmp_path / "probes"))
    text = (bundled("scenes") / "aparicio2021-room.toml").read_text()
    (tmp_path / "scene.toml").write_text(text.replace("[signal]\n", '[signal]\ngain_poses = "call"\n', 1))
    (tmp_path / "s.toml").write_text(HYBRID)
    t = pq.read_table(run_study(tmp_path / "s.toml", tmp_path / "out")).to_pydict()
    assert len(set(t["gain_v_per_a"])) == 1 and len(t["gain_v_per_a"]) == 4 * 2
    assert np.all(np.asarray(t["adc_utilisation"]) <= 0.8 + 1e-9) and not any(t["clipped"])
