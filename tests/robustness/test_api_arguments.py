"""The Python API refuses unknown or inapplicable keyword arguments and non-integral counts, naming
the argument (issue 15, group 12): a TypeError for a wrong type or an unknown name, a ValueError for
a value out of range (both :class:`qadasim.InputError`, so the command line reports them)."""
import numpy as np
import pytest

import qadasim as q
from qadasim.signal import measure
from qadasim.study import run_study

SC = q.load_scene("aparicio2021")
P = [[0.3, 0.2, 0.0, 0.0, 0.0, 0.5]]


@pytest.mark.parametrize("call, exc, name", [
    (lambda: q.render(SC, P, bogus=1), TypeError, "bogus"),
    (lambda: q.render(SC, P, samples=4096), TypeError, "samples"),              # raytrace option, analytic engine
    (lambda: q.render(SC, P, engine="magic"), ValueError, "engine"),
    (lambda: q.render(SC, [[0, 0, np.nan, 0, 0, 0]]), ValueError, "poses"),
    (lambda: q.render(SC, [[0, 0, 0]]), ValueError, "poses"),
    (lambda: q.render(SC, "not poses"), ValueError, "poses"),
    (lambda: q.render(SC, P, engine="raytrace", samples=2.5), TypeError, "samples"),
    (lambda: q.render(SC, P, engine="raytrace", bounces=True), TypeError, "bounces"),
    (lambda: q.locate(SC, P, bogus=1), TypeError, "bogus"),
    (lambda: q.locate(SC, P, algorithm=None), TypeError, "algorithm"),
    (lambda: q.locate(SC, P, inverse="linear"), ValueError, "inverse"),
    (lambda: q.estimate(SC, P, realizations=2.5), TypeError, "realizations"),
    (lambda: q.estimate(SC, P, realizations=True), TypeError, "realizations"),
    (lambda: q.estimate(SC, P, realizations=0), ValueError, "realizations"),
    (lambda: q.estimate(SC, P, realizations="3"), TypeError, "realizations"),
    (lambda: q.estimate(SC, P, algorithm=None), TypeError, "algorithm"),
    (lambda: q.estimate(SC, P, algorithm=[]), TypeError, "algorithm"),
    (lambda: q.estimate(SC, P, algorithm=["ippe", "nope"]), ValueError, "algorithm"),
    (lambda: q.estimate(SC, P, snr_db=float("nan")), ValueError, "snr_db"),
    (lambda: q.estimate(SC, P, snr_db="10"), TypeError, "snr_db"),
    (lambda: q.estimate(SC, P, seed=-1), ValueError, "seed"),
    (lambda: q.estimate(SC, P, seed=1.0), TypeError, "seed"),
    (lambda: q.estimate(SC, P, noise="loud"), ValueError, "noise"),
    (lambda: q.estimate(SC, P, ratio_rule="max"), ValueError, "ratio_rule"),
    (lambda: q.estimate(SC, P, bogus=1), TypeError, "bogus"),
    (lambda: q.summarize(None), TypeError, "est"),
    (lambda: q.summarize({"ok": []}), TypeError, "est"),
    (lambda: measure(q.render(SC, P), SC, realizations=2.5), TypeError, "realizations"),
    (lambda: run_study("quick", "/tmp/never", workers=1.5), TypeError, "workers"),
    (lambda: run_study("quick", "/tmp/never", workers=0), ValueError, "workers"),
    (lambda: run_study("quick", "/tmp/never", resume="yes"), TypeError, "resume"),
    (lambda: run_study(42, "/tmp/never"), TypeError, "study"),
    (lambda: SC.replace("receiver.aperture.side_mm", "3"), ValueError, "side_mm"),
])
def test_bad_arguments_name_themselves(call, exc, name):
    with pytest.raises(exc, match=name) as e:
        call()
    assert isinstance(e.value, q.InputError), type(e.value)
    assert "\n" not in str(e.value).strip() or isinstance(e.value, q.SceneError)


def test_numpy_integers_are_counts():
    est = q.estimate(SC, P, realizations=np.int64(3), seed=np.int32(1), snr_db=np.float64(30))
    assert est.ok.shape == (1, 3) and est.ok.all()


# ---------------------------------------------------------------- issue 23, group 13: data arguments
from qadasim.engines.probes import load_probes  # noqa: E402
from qadasim.pipeline import MAX_SIGNAL_SAMPLES, image_points, solve  # noqa: E402
from qadasim.study.store import read_dataframe, to_xarray as study_xarray  # noqa: E402

R1 = q.render(SC, P)
SC3 = SC.replace("leds", SC.model_dump(mode="json")["leds"][:3])


@pytest.mark.parametrize("call, name, why", [
    (lambda: q.render(42, P), "scene", "got int"),
    (lambda: q.render(None, P), "scene", "got NoneType"),
    (lambda: q.load_scene(3.5), "scene", "got float"),
    (lambda: q.render(SC, P, options="samples=4096"), "options", "got str"),
    (lambda: q.estimate(SC, P * 2, realizations=2, pose_ids=[0]), "pose_ids", "need 2 ids"),
    (lambda: q.estimate(SC, P, realizations=2, pose_ids="a"), "pose_ids", "must be integers"),
    (lambda: q.estimate(SC, P, realizations=2, pose_ids=[0.5]), "pose_ids", "must be integers"),
    (lambda: q.estimate(SC, P, realizations=2, pose_ids=[-1]), "pose_ids", "≥ 0"),
    (lambda: measure(R1, SC, pose_ids=[[0], [1]]), "pose_ids", "need 1 ids"),
    (lambda: q.estimate(SC, P, realizations=2, led_positions=np.zeros((2, 3))), "led_positions", "does not fit"),
    (lambda: q.estimate(SC, P, realizations=2, led_positions="x"), "led_positions", "must be numbers"),
    (lambda: q.estimate(SC, P, realizations=2, led_positions=np.full((4, 3), np.nan)), "led_positions", "finite"),
    (lambda: solve(SC, np.zeros((1, 4)), np.ones((1, 4), bool)), "image_points", "expected shape"),
    (lambda: solve(SC, np.zeros((1, 4, 2)), np.ones((1, 3), bool)), "valid", "does not fit"),
    (lambda: solve(SC, np.zeros((1, 4, 2)), np.ones((1, 4), bool), truth=P * 2), "truth", "2 poses for 1"),
    (lambda: q.estimate(SC, P * 2, realizations=2, response=R1), "response", "1 poses, but 2"),
    (lambda: q.locate(SC, P * 2, response=R1), "response", "1 poses, but 2"),
    (lambda: q.locate(SC, [[0.1, 0, 0, 0, 0, 0]], response=R1), "response", "other poses"),
    (lambda: q.locate(SC3, P, response=R1), "response", "LEDs"),
    (lambda: q.locate(SC.replace("leds[0].power_w", 2.0), P, response=R1), "response", "LED powers"),
    (lambda: q.locate(SC, P, response={"power_w": 1}), "response", "ChannelResponse"),
    (lambda: q.locate(SC, P, room_model=["aparicio2021-room"]), "room_model", "got list"),
    (lambda: q.estimate(SC, P, realizations=2, room_model=3), "room_model", "got int"),
    (lambda: q.estimate(SC, P, realizations=2, snr_reference="x"), "snr_reference", "choose one of"),
    (lambda: SC.replace(123, 1), "replace", "got 123"),
    (lambda: SC.replace(None, 1), "replace", "got None"),
    (lambda: SC.replace({"leds[0].power_w": 1.0, 7: 1}), "replace", "got 7"),
    (lambda: read_dataframe("/nonexistent/study-out"), "/nonexistent/study-out", "no results.parquet"),
    (lambda: read_dataframe(None), "out", "got NoneType"),
    (lambda: load_probes(None), "probes", "got NoneType"),
    (lambda: q.register_engine(3, "three"), "register_engine", "Engine class"),
    (lambda: q.scene_to_si("aparicio2021"), "scene", "got str"),
    (lambda: q.render(SC, q.Pose("a", 0, 0)), "poses", "expected numbers"),
    (lambda: q.render(SC, [q.Pose([1], 0, 0)]), "poses", "expected numbers"),
    (lambda: q.rotation_matrix("a", 0, 0), "alpha, beta, gamma", "must be numbers"),
    (lambda: q.project("x", P, 0.00255), "points", "world points"),
    (lambda: q.project(SC.led_positions, P, "h"), "h_ap", "finite number"),
    (lambda: image_points(SC, "a", "b"), "px", "must be numbers"),
    (lambda: R1.delay_stats(), "delay_stats", "no channel impulse response"),
    (lambda: measure("x", SC), "response", "ChannelResponse"),
    (lambda: measure(R1, SC3), "response", "4 LEDs, the scene has 3"),
    (lambda: measure(R1, SC, snr_db="x"), "snr_db", "must be a number"),
    (lambda: measure(R1, SC, snr_reference="x"), "snr_reference", "Input should be"),
    (lambda: measure(R1, SC, noise="loud"), "noise", "Input should be"),
    (lambda: measure(R1, SC, workers="a"), "workers", "must be an integer"),
    (lambda: measure(R1, SC, workers=0), "workers", "must be in 1"),
    (lambda: run_study("quick", None), "out", "got NoneType"),
    (lambda: study_xarray(None), "df", "got NoneType"),
])
def test_bad_data_arguments_name_themselves(call, name, why):
    with pytest.raises(q.InputError) as e:
        call()
    msg = str(e.value)
    assert msg.startswith(name) or f"{name}:" in msg, msg
    assert why in msg, msg
    assert "\n" not in msg.strip(), msg


def test_study_folder_with_a_file_not_a_table(tmp_path):
    (tmp_path / "results.parquet").write_bytes(b"not parquet")
    with pytest.raises(q.StudyError, match="not a readable Parquet file"):
        read_dataframe(tmp_path)
    with pytest.raises(q.StudyError, match="no results.parquet"):
        read_dataframe(tmp_path / "empty-folder")


def test_empty_probe_file(tmp_path):
    (tmp_path / "p.npz").write_bytes(b"")
    with pytest.raises(q.ProbeError, match=r"p\.npz.*empty"):
        load_probes(tmp_path / "p.npz")


def test_a_list_may_mix_poses_and_rows():
    """A list of Pose objects and rows of six numbers is one batch (each item a pose), in order."""
    mixed = q.render(SC, [q.Pose(0.3, 0.2, 0, 0, 0, 0.5), [0.1, 0.1, 0, 0, 0, 0]])
    rows = q.render(SC, [[0.3, 0.2, 0, 0, 0, 0.5], [0.1, 0.1, 0, 0, 0, 0]])
    assert np.array_equal(mixed.power_w, rows.power_w)
    with pytest.raises(q.InputError, match="poses"):
        q.render(SC, [q.Pose(0, 0, 0), [1, 2, 3]])


@pytest.mark.parametrize("algs", ["ippe", ["ippe", "lm"]])
def test_empty_batches_export(algs):
    """No poses is an empty result, not a failure, through every export."""
    for est in (q.locate(SC, np.zeros((0, 6)), algorithm=algs),
                q.estimate(SC, np.zeros((0, 6)), algorithm=algs, realizations=2)):
        assert len(est.to_dataframe()) == 0
        ds = est.to_xarray()
        assert ds.sizes["pose"] == 0


def test_a_response_of_this_scene_and_poses_is_reused():
    est = q.locate(SC, P, response=R1)
    assert est.response is R1 and est.ok.all()


def test_estimate_cost_bound_before_work():
    """20 000 poses × 200 realizations (8e9 record samples, minutes) is refused at once, naming the
    arguments and the bound, before the render."""
    import time
    poses = np.tile(P, (20_000, 1))
    t = time.perf_counter()
    with pytest.raises(q.ResourceError, match=r"poses/realizations: 20,000 poses × 200 realizations") as e:
        q.estimate(SC, poses, realizations=200)
    assert time.perf_counter() - t < 5
    assert f"{MAX_SIGNAL_SAMPLES:.0e}" in str(e.value)


def test_study_chunk_beyond_the_signal_bound(tmp_path):
    from qadasim.study.spec import load_study
    study = load_study("quick")[0].model_copy(update={"realizations": 1_000_000})
    with pytest.raises(q.ResourceError, match="chunk_poses"):
        run_study(study, tmp_path / "out")
    assert not (tmp_path / "out").exists()
