"""Tables out: ChannelResponse, Estimate and study results as pandas/xarray with named dims and
units, and .mat/HDF5 export — every round trip without loss."""
import subprocess
import sys

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

import qadasim as q
from qadasim.channel import ChannelResponse
from qadasim.cli import main
from qadasim.config import REPO_ROOT
from qadasim.pipeline import estimate
from qadasim.report.export import read_response, write_response
from qadasim.study import load_study, run_study
from qadasim.study.store import DIMS, read_dataframe, to_xarray

POSES = np.array([[0.5, 0.5, 0.0, 0.02, -0.01, 0.5], [-0.3, 0.2, 0.0, 0.0, 0.0, 2.0], [0.0, 0.0, 0.0, 0, 0, 0]])
FIELDS = ("power_w", "current_a", "status", "direct_w", "stderr_w", "multipath_w", "multipath_tail_w", "cir_w", "poses",
          "led_power_w")


def _same(a: ChannelResponse, b: ChannelResponse):
    for k in FIELDS:
        x, y = getattr(a, k), getattr(b, k)
        assert (x is None and y is None) or np.array_equal(x, y), k
    assert a.led_ids == b.led_ids and a.engine == b.engine and a.cir_bin_s == b.cir_bin_s


@pytest.fixture(scope="module")
def traced():
    try:
        from qadasim.engines.raytrace import configure

        configure()
    except Exception as e:  # noqa: BLE001
        pytest.skip(f"no ray tracer: {e}")
    return q.render("aparicio2021-room", POSES[:2], engine="raytrace", bounces=2, samples=2048, paths=128)


def test_render_round_trips_analytic(tmp_path):
    r = q.render("aparicio2021", POSES)
    ds = r.to_xarray()
    assert ds["power_w"].dims == ("pose", "led", "quadrant") and ds["power_w"].attrs["units"] == "W"
    assert list(ds["quadrant"].values) == ["Q1", "Q2", "Q3", "Q4"] and ds["gamma"].attrs["units"] == "rad"
    np.testing.assert_array_equal(ds["x"].values, POSES[:, 0])
    _same(r, ChannelResponse.from_xarray(ds))
    df = r.to_dataframe()
    assert df.index.names == ["pose", "led", "quadrant"] and len(df) == 3 * 4 * 4
    assert df.loc[(1, "L3", "Q2"), "power_w"] == r.power_w[1, 2, 1]
    _same(r, ChannelResponse.from_dataframe(df))
    for f in ("r.mat", "r.h5"):
        write_response(r, tmp_path / f)
        _same(r, read_response(tmp_path / f))


def test_render_round_trips_with_orders_and_cir(traced, tmp_path):
    r = traced
    ds = r.to_xarray()
    assert ds["multipath_w"].dims == ("pose", "led", "quadrant", "order") and list(ds["order"].values) == [1, 2]
    assert ds["cir_w"].dims[-1] == "delay" and ds["delay"].values[1] == pytest.approx(r.cir_bin_s)
    assert "direct_stderr_w" in ds
    for back in (ChannelResponse.from_xarray(ds), ChannelResponse.from_dataframe(r.to_dataframe())):
        _same(r, back)
    for f in ("r.mat", "r.h5"):
        write_response(r, tmp_path / f)
        b = read_response(tmp_path / f)
        _same(r, b)
        np.testing.assert_array_equal(b.direct_stderr_w, r.direct_stderr_w)


def test_render_cli_writes_mat_and_hdf5(tmp_path, capsys):
    for f in ("x.mat", "x.h5"):
        assert main(["render", "aparicio2021", "--pose", "0.3", "0", "0", "0", "0", "30", "--out", str(tmp_path / f)]) == 0
        b = read_response(tmp_path / f)
        np.testing.assert_allclose(b.poses[0, 5], np.radians(30), rtol=1e-15)
    out = capsys.readouterr().out
    assert "np.float64" not in out


def test_estimate_as_tables():
    est = estimate(q.load_scene("aparicio2021"), POSES[:2], realizations=3, snr_db=20, algorithm="lm", seed=0)
    df = est.to_dataframe()
    assert df.index.names == ["algorithm", "pose", "realization"] and len(df) == 6
    np.testing.assert_array_equal(df["err_position"].to_numpy(), est.errors["position"].reshape(-1))
    np.testing.assert_array_equal(df["x_true"].to_numpy(), np.repeat(POSES[:2, 0], 3))
    assert est["lm"].to_dataframe().index.names == ["pose", "realization"]
    ds = est.to_xarray()
    assert ds["image_points"].dims == ("pose", "realization", "led", "axis")       # one measurement for all
    assert ds["estimate"].dims == ("algorithm", "pose", "realization", "component")
    np.testing.assert_array_equal(ds["estimate"].sel(algorithm="lm").values, est.poses)


def test_study_table_round_trips(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('name = "t"\nscene = "aparicio2021"\nrealizations = 3\nalgorithms = ["ippe", "epnp"]\nseed = 0\n'
                 "chunk_poses = 4\n[poses]\npoints_m = [[0, 0, 0], [0.5, 0.5, 0], [1, 1, 0]]\ngamma_deg = [0, 120]\n"
                 '[noise]\nmode = "snr"\nsnr_db = [10.0, 20.0]\n')
    st, _, text, path = load_study(str(f))
    run_study(st, tmp_path / "out", study_text=text, base_dir=path.parent)
    df = read_dataframe(tmp_path / "out")
    ref = pq.read_table(tmp_path / "out" / "results.parquet").to_pandas()
    pd.testing.assert_frame_equal(df, ref)                      # every column, NaNs and dtypes included
    assert df.attrs["study"]["name"] == "t" and df.attrs["units"]["err_x_m"] == "m"
    assert df.attrs["units"]["gamma_true_deg"] == "deg"
    ds = to_xarray(df)
    assert ds["err_position_m"].dims == ("pose", "snr", "algorithm", "realization")
    back = ds.to_dataframe().reset_index().rename(columns={"pose": "pose_id", "snr": "snr_db"})[df.columns]
    key = list(DIMS)
    a = df.sort_values(key).reset_index(drop=True)
    b = back.sort_values(key).reset_index(drop=True).astype(df.dtypes.to_dict())
    pd.testing.assert_frame_equal(a, b)


@pytest.mark.slow
def test_api_tour_runs(tmp_path):
    r = subprocess.run([sys.executable, str(REPO_ROOT / "docs/examples/api_tour.py"), str(tmp_path)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "tour done" in r.stdout and (tmp_path / "render.mat").is_file()


def test_replace_with_a_key_missing_its_table_says_which_key_was_meant():
    with pytest.raises(q.SceneError, match=r"did you mean 'receiver\.aperture\.side_mm'"):
        q.load_scene("aparicio2021").replace("aperture.side_mm", 3.0)
    assert q.load_scene("aparicio2021").replace("receiver.aperture.side_mm", 3.0).receiver.aperture.side == 3e-3


def test_hdf5_export_carries_the_dc_gains(tmp_path):
    import h5py

    r = q.render("aparicio2021", POSES)
    write_response(r, tmp_path / "r.h5")
    with h5py.File(tmp_path / "r.h5") as f:
        np.testing.assert_array_equal(f["dc_gain__los"][()], r.dc_gain()["los"])
        assert f["power_w"].attrs["dims"] == "pose,led,quadrant" and f["power_w"].attrs["units"] == "W"
