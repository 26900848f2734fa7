"""Acquisition files (qadasim.signal.recording): the format's round trip, its checks, and the
records of a chain run decoded again (synchronous, and with unknown start offsets and 50 ppm clocks)."""
import numpy as np
import pytest

from qadasim.config import load_scene
from qadasim.errors import InputError
from qadasim.pipeline import estimate, image_points, solve
from qadasim.signal.frontend import combination_matrix
from qadasim.signal.recording import Recorder, read_recording, receive_recording, write_recording

SCENE = load_scene("aparicio2021")
FS = SCENE.signal.sample_rate_hz
N_P = SCENE.signal.code.length * SCENE.signal.samples_per_chip
META = dict(sample_rate_hz=FS, led_ids=SCENE.led_ids, led_codes=[0, 1, 2, 3])
POSES = np.array([[0.3, 0.2, 0.0, 0.0, 0.0, np.radians(30)], [-0.4, 0.1, 0.1, 0.05, -0.03, 2.0]])


@pytest.mark.parametrize("suffix", [".npz", ".h5"])
def test_round_trip_codes_and_quadrants(tmp_path, suffix):
    rng = np.random.default_rng(0)
    codes = rng.integers(-2048, 2048, (2, 3, N_P)).astype(np.int16)
    vpc = np.array([1e-3, 2e-4, 2e-4])
    f = tmp_path / f"c{suffix}"
    write_recording(f, codes, units="adc_codes", volts_per_code=vpc, difference_gain=5.0,
                    start_time="2024-05-01T12:00:00Z", poses=POSES, pose_ids=[3, 4], **META)
    r = read_recording(f, SCENE)
    assert r.data.dtype == np.int16 and r.start_time == "2024-05-01T12:00:00Z" and r.pose_ids.tolist() == [3, 4]
    np.testing.assert_array_equal(r.data, codes)
    np.testing.assert_allclose(r.volts(), codes * vpc[None, :, None] / np.array([1, 5, 5])[None, :, None], rtol=1e-15)
    np.testing.assert_array_equal(r.poses, POSES)
    quad = rng.normal(0, 1, (1, 4, 2 * N_P))
    fq = tmp_path / f"q{suffix}"
    write_recording(fq, quad, channels=("q1", "q2", "q3", "q4"), difference_gain=None, **META)
    rq = read_recording(fq, SCENE)
    np.testing.assert_allclose(rq.volts(), np.einsum("cq,rqn->rcn", combination_matrix(4), quad), rtol=1e-14)


def _npz(path, **over):
    raw = {"format": "qadasim-recording", "version": 1, "sample_rate_hz": FS, "channels": ["sum", "lr", "bt"],
           "units": "V", "difference_gain": 1.0, "data": np.zeros((1, 3, N_P)), "led_ids": SCENE.led_ids,
           "led_codes": [0, 1, 2, 3]}
    raw.update(over)
    np.savez(path, **{k: np.asarray(v) for k, v in raw.items() if v is not None})
    return path


@pytest.mark.parametrize("over, key", [
    (dict(data=np.zeros((1, 2, N_P)), channels=["sum", "lr"]), "channels"),
    (dict(data=np.zeros((1, 2, N_P))), "data"),
    (dict(channels=["sum", "x", "y"]), "channels"),
    (dict(sample_rate_hz=FS / 2), "sample_rate_hz"),
    (dict(data=np.zeros((1, 3, N_P + 7))), "data"),
    (dict(data=np.full((1, 3, N_P), np.nan)), "data"),
    (dict(data=np.zeros((1, 3, N_P), np.int32)), "data"),
    (dict(data=np.zeros((1, 3, N_P), complex)), "data"),
    (dict(units="adc_codes", data=np.zeros((1, 3, N_P), np.int16)), "volts_per_code"),
    (dict(sample_rate_hz=None), "sample_rate_hz"),
    (dict(difference_gain=None), "difference_gain"),
    (dict(led_codes=[0, 1, 2, 5]), "led_codes"),
    (dict(format="something"), "format"),
    (dict(version=7), "version"),
    (dict(start_time="yesterday"), "start_time"),
    (dict(poses=np.zeros((2, 6))), "poses"),
])
def test_bad_files_name_the_key(tmp_path, over, key):
    f = _npz(tmp_path / "bad.npz", **over)
    with pytest.raises(InputError) as e:
        read_recording(f, SCENE)
    msg = str(e.value)
    assert "\n" not in msg and str(f) in msg and f"{key}:" in msg


def test_truncated_and_foreign_files(tmp_path):
    f = _npz(tmp_path / "ok.npz", data=np.random.default_rng(1).normal(size=(2, 3, N_P)))
    cut = tmp_path / "cut.npz"
    cut.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    h = tmp_path / "cut.h5"
    write_recording(tmp_path / "full.h5", np.ones((1, 3, N_P)), **META)
    h.write_bytes((tmp_path / "full.h5").read_bytes()[:1000])
    csv = tmp_path / "rec.csv"
    csv.write_text("sum,lr,bt\n1,2,3\n")
    for bad in (cut, h, csv, tmp_path / "missing.npz"):
        with pytest.raises(InputError) as e:
            read_recording(bad, SCENE)
        assert "\n" not in str(e.value) and str(bad) in str(e.value)


def _decode(files, scene, acquisition=None):
    """Position errors [m] (NaN: no pose) and poses of every record, pose by pose."""
    errs, poses = [], []
    for f in files:
        r = read_recording(f, scene)
        o = receive_recording(r, scene, acquisition)
        xr, valid = image_points(scene, o["px"], o["py"])
        est = solve(scene, xr[None], (valid & o["detect"])[None], "ippe", truth=r.poses[:1])
        errs.append(np.where(est.ok[0], est.errors["position"][0], np.nan))
        poses.append(est.poses[0])
    return np.concatenate(errs), np.stack(poses)


def test_chain_records_decode_to_the_same_poses(tmp_path):
    rec = Recorder(tmp_path, SCENE, POSES, 3, fmt="h5")
    res = estimate(SCENE, POSES, realizations=3, snr_db=30, on_record=rec)
    assert [f.name for f in rec.files] == ["pose_000000.h5", "pose_000001.h5"]
    _, poses = _decode(rec.files, SCENE)
    assert res.ok.all()
    assert np.abs(poses - res.poses).max() <= 1e-9


def test_unknown_start_offsets_and_50_ppm_clocks_decode(tmp_path):
    """Random code phases and ±50 ppm LED clocks: the fractional receiver's error is about the
    synchronous recording's (measured, 40 dB, 8 records: median 0.0598 m against 0.0583 m through
    the grid receiver), where the grid receiver's is not (0.370 m)."""
    rng = np.random.default_rng(1)
    poses = np.c_[rng.uniform(-0.5, 0.5, (2, 2)), np.zeros((2, 3)), rng.uniform(-np.pi, np.pi, 2)]
    late = SCENE.replace("signal.hardware", {"timing": {"offsets": "random", "clock_ppm": 50.0}})
    med = {}
    for name, sc in (("sync", SCENE), ("async", late)):
        (tmp_path / name).mkdir()
        rec = Recorder(tmp_path / name, sc, poses, 4)
        estimate(sc, poses, realizations=4, snr_db=40, on_record=rec)
        for acq in ("grid", "fractional"):
            e, _ = _decode(rec.files, SCENE, acq)
            assert np.isfinite(e).all()
            med[name, acq] = np.median(e)
    assert med["async", "fractional"] < 1.3 * med["sync", "grid"]
    assert med["async", "grid"] > 2 * med["sync", "grid"]


def test_codes_and_quadrants_of_a_chain_run_decode_the_same(tmp_path):
    """What a hardware user writes: the ADC's integer codes with the difference stages' gain, or
    the four quadrants; both give the chain's ratios again."""
    blocks = []
    res = estimate(SCENE, POSES[:1], realizations=2, snr_db=30, on_record=lambda p, r0, v: blocks.append(v.copy()))
    s = res.measurement.settings
    v = np.concatenate(blocks)
    gains = np.array([1.0, s.difference_gain, s.difference_gain])
    step = s.adc.full_scale_v / 2 ** s.adc.bits
    codes = v * gains[None, :, None] / step
    np.testing.assert_allclose(codes, np.rint(codes), atol=1e-6)       # the records are whole codes
    fc = write_recording(tmp_path / "codes.h5", np.rint(codes).astype(np.int16), units="adc_codes",
                         volts_per_code=[step] * 3, difference_gain=s.difference_gain, **META).path
    quad = np.einsum("qc,rcn->rqn", np.linalg.pinv(combination_matrix(4)), v)
    fq = write_recording(tmp_path / "quad.npz", quad, channels=("q1", "q2", "q3", "q4"), **META).path
    ref = receive_recording(write_recording(tmp_path / "v.npz", v, **META), SCENE)
    for f in (fc, fq):
        o = receive_recording(read_recording(f, SCENE), SCENE)
        assert (o["detect"] == ref["detect"]).all()
        np.testing.assert_allclose(o["px"], ref["px"], atol=1e-12)
        np.testing.assert_allclose(o["py"], ref["py"], atol=1e-12)
    np.testing.assert_allclose(ref["px"], res.measurement.px[0], atol=1e-15)
