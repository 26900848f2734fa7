"""``qadasim decode`` and ``estimate --record``: the round trip, an asynchronous recording, and
one-line errors for bad acquisition files."""
import json

import numpy as np
import pytest

from qadasim.cli import main
from qadasim.config import load_scene
from qadasim.config.dump import scene_toml

SCENE = load_scene("aparicio2021")
N_P = SCENE.signal.code.length * SCENE.signal.samples_per_chip
POSES = [["--pose", "0.3", "0.2", "0", "0", "0", "30"], ["--pose", "-0.4", "0.1", "0.1", "2", "-1", "110"]]


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _record(capsys, folder, scene="aparicio2021", snr="30", n=3, *extra):
    code, out, err = _run(capsys, "estimate", scene, *POSES[0], *POSES[1], "--snr-db", snr, "--realizations", n,
                          "--record", folder, "--json", "-q", *extra)
    assert code == 0, err
    return json.loads(out)


def _decode(capsys, files, *extra, scene="aparicio2021"):
    code, out, err = _run(capsys, "decode", *files, "--scene", scene, "--json", "-q", *extra)
    assert code == 0, err
    return json.loads(out)


def _xyz(d):
    return np.array([[d[k] for k in ("x", "y", "z", "alpha_deg", "beta_deg", "gamma_deg")]])


@pytest.mark.parametrize("fmt", ["npz", "h5"])
def test_record_decode_round_trip(capsys, tmp_path, fmt):
    est = _record(capsys, tmp_path / "rec", "aparicio2021", "30", 3, "--record-format", fmt)
    files = sorted((tmp_path / "rec").iterdir())
    assert [f.name for f in files] == [f"pose_00000{i}.{fmt}" for i in range(2)]
    dec = _decode(capsys, files)
    recs = dec["records"]
    assert len(recs) == 6 and dec["acquisition"] == "grid"
    worst = 0.0
    for i, p in enumerate(est["poses"]):
        for j, r in enumerate(p["realizations"]):
            d = recs[3 * i + j]
            assert d["pose_id"] == i and d["record"] == j and d["ok"] == r["ok"] is True
            assert [l["led"] for l in d["leds"] if l["detected"]] == r["leds_detected"]
            a, b = _xyz(d["estimate"]), _xyz(r["estimate"])
            worst = max(worst, np.abs(a[:, :3] - b[:, :3]).max())
            np.testing.assert_allclose(a[:, 3:], b[:, 3:], atol=1e-7)
            assert d["error"]["position_m"] == pytest.approx(r["error"]["position_m"], abs=1e-9)
            assert _xyz(d["truth"]) == pytest.approx(_xyz(p["truth"]))
    assert worst <= 1e-9
    code, out, _ = _run(capsys, "decode", files[0], "--scene", "aparicio2021", "-q")
    assert code == 0 and "record 2 (pose 0)" in out and "estimate x=" in out and "error" in out


def test_asynchronous_50_ppm_recording_decodes(capsys, tmp_path):
    """Unknown start offsets and ±50 ppm clocks, written by the chain as built: the fractional
    receiver's median position error is about the synchronous recording's (measured, 40 dB, 6
    records on the same noise: 0.0691 m against 0.0663 m; the grid receiver on the asynchronous
    records 0.334 m)."""
    late = SCENE.replace("signal.hardware", {"timing": {"offsets": "random", "clock_ppm": 50.0}})
    toml = tmp_path / "late.toml"
    toml.write_text(scene_toml(late))
    _record(capsys, tmp_path / "sync", "aparicio2021", "40")
    _record(capsys, tmp_path / "async", toml, "40")
    med = {}
    for name in ("sync", "async"):
        files = sorted((tmp_path / name).iterdir())
        for acq in ("grid", "fractional"):
            recs = _decode(capsys, files, "--acquisition", acq)["records"]
            assert all(r["ok"] for r in recs)
            med[name, acq] = np.median([r["error"]["position_m"] for r in recs])
            if acq == "fractional":
                assert all(abs(l["clock_offset_ppm"]) < 60 for r in recs for l in r["leds"])
    assert med["async", "fractional"] < 1.3 * med["sync", "grid"]
    assert med["async", "grid"] > 2 * med["sync", "grid"]


def _bad(tmp_path, name, **over):
    raw = {"format": "qadasim-recording", "version": 1, "sample_rate_hz": SCENE.signal.sample_rate_hz,
           "channels": ["sum", "lr", "bt"], "units": "V", "difference_gain": 1.0, "data": np.zeros((1, 3, N_P)),
           "led_ids": SCENE.led_ids, "led_codes": [0, 1, 2, 3]}
    raw.update(over)
    f = tmp_path / name
    np.savez(f, **{k: np.asarray(v) for k, v in raw.items()})
    return f


def test_bad_recordings_one_line(capsys, tmp_path):
    good = _bad(tmp_path, "good.npz", data=np.random.default_rng(0).normal(size=(1, 3, N_P)))
    cut = tmp_path / "cut.npz"
    cut.write_bytes(good.read_bytes()[:3000])
    csv = tmp_path / "rec.csv"
    csv.write_text("sum,lr,bt\n0,0,0\n")
    cases = [(_bad(tmp_path, "ch.npz", data=np.zeros((1, 4, N_P))), "data: 4 channels"),
             (_bad(tmp_path, "fs.npz", sample_rate_hz=44100.0), "sample_rate_hz: 44100 Hz"),
             (_bad(tmp_path, "nan.npz", data=np.full((1, 3, N_P), np.nan)), "NaN"),
             (_bad(tmp_path, "per.npz", data=np.zeros((1, 3, N_P + 1))), "whole number of code periods"),
             (cut, "cannot read it"), (csv, "suffix"), (tmp_path / "none.h5", "no such file")]
    for f, what in cases:
        code, out, err = _run(capsys, "decode", f, "--scene", "aparicio2021")
        lines = err.strip().splitlines()
        assert code == 2 and out == "" and len(lines) == 1, err
        assert lines[0].startswith("qadasim decode: error: recording") and str(f) in lines[0] and what in lines[0]
        assert "Traceback" not in err
    code, _, err = _run(capsys, "estimate", "aparicio2021", *POSES[0], "--record-format", "h5")
    assert code == 2 and "--record-format" in err and len(err.strip().splitlines()) == 1
