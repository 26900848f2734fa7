"""The qadasim command line: JSON contracts, CSV solve, and clear errors before any work."""
import csv
import json

import numpy as np
import pytest

import qadasim as q
from qadasim.cli import main
from qadasim.geometry import project


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_scene_json(capsys):
    code, out, _ = _run(capsys, "scene", "aparicio2021", "--json")
    d = json.loads(out)
    assert code == 0
    assert [l["id"] for l in d["leds"]] == ["L1", "L2", "L3", "L4"]
    assert d["leds"][2]["position"] == [-0.6, -0.6, 3.4]
    assert d["receiver"]["aperture"]["height"] == pytest.approx(2.55e-3)
    assert d["receiver"]["diode"]["gap"] == pytest.approx(42e-6)


def test_render_json_matches_api(capsys, tmp_path):
    poses = tmp_path / "p.csv"
    poses.write_text("x,y,z,alpha_deg,beta_deg,gamma_deg\n0.3,-0.2,0,1,2,30\n1,1,0,0,0,120\n")
    code, out, _ = _run(capsys, "render", "aparicio2021", "--pose", "0", "0", "0", "0", "0", "0",
                        "--poses", str(poses), "--json")
    d = json.loads(out)
    assert code == 0 and d["engine"] == "analytic" and len(d["poses"]) == 3
    rec = d["poses"][1]
    assert rec["pose"]["gamma_deg"] == pytest.approx(30)
    api = q.render("aparicio2021", [0.3, -0.2, 0, np.radians(1), np.radians(2), np.radians(30)])
    np.testing.assert_allclose([l["power_w"] for l in rec["leds"]], api.power_w[0], rtol=1e-12)
    px, _ = api.ratios()
    assert rec["leds"][0]["px"] == pytest.approx(px[0, 0])
    assert {"id", "status", "power_w", "current_a", "px", "py"} <= set(rec["leds"][0])


def test_solve_csv(capsys, tmp_path):
    sc = q.load_scene("aparicio2021")
    P = np.array([[0.2, 0.1, 0.0, 0.02, -0.01, 0.5], [-0.4, 0.7, 0.1, 0.0, 0.03, 2.0]])
    img = project(sc.led_positions, P, sc.calibration.height)
    f = tmp_path / "img.csv"
    with f.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["pose_id", "led", "x_r", "y_r"])
        for i in range(2):
            for k, lid in enumerate(sc.led_ids):
                w.writerow([f"p{i}", lid, repr(float(img[i, k, 0])), repr(float(img[i, k, 1]))])
        w.writerow(["short", "L1", 0.0, 0.0])     # one point only
    out = tmp_path / "poses.csv"
    code, _, _ = _run(capsys, "solve", "aparicio2021", "--image-points", str(f), "--out", str(out))
    rows = list(csv.DictReader(out.open()))
    assert code == 0 and [r["pose_id"] for r in rows] == ["p0", "p1", "short"]
    for i in range(2):
        assert rows[i]["ok"] == "true"
        assert float(rows[i]["x"]) == pytest.approx(P[i, 0], abs=1e-9)
        assert float(rows[i]["gamma_deg"]) == pytest.approx(np.degrees(P[i, 5]), abs=1e-6)
    assert rows[2]["ok"] == "false" and "too few points" in rows[2]["reason"] and rows[2]["x"] == ""


def test_locate_json(capsys):
    code, out, _ = _run(capsys, "locate", "aparicio2021", "--pose", "0.5", "0.5", "0", "0", "0", "30",
                        "--inverse", "exact", "--json")
    d = json.loads(out)
    r = d["poses"][0]["realizations"][0]
    assert code == 0 and r["ok"] and abs(r["error"]["position_m"]) < 1e-9


@pytest.mark.parametrize("argv, needle", [
    (["render", "aparicio2021"], "--pose"),
    (["render", "nosuchscene"], "not found"),
    (["render", "aparicio2021", "--pose", "0", "0", "0", "0", "0", "0", "--bounces", "2"], "--bounces"),
    (["render", "aparicio2021", "--poses", "missing.csv"], "--poses"),
    (["solve", "aparicio2021", "--image-points", "missing.csv"], "--image-points"),
])
def test_errors_name_the_argument(capsys, argv, needle):
    code, out, err = _run(capsys, *argv)
    assert code == 2 and needle in err and out == ""


def test_bad_csv_columns(capsys, tmp_path):
    f = tmp_path / "p.csv"
    f.write_text("x,y,z\n0,0,0\n")
    code, _, err = _run(capsys, "render", "aparicio2021", "--poses", str(f))
    assert code == 2 and "alpha_deg" in err
    f.write_text("pose_id,led,x_r,y_r\n0,L9,0,0\n")
    code, _, err = _run(capsys, "solve", "aparicio2021", "--image-points", str(f))
    assert code == 2 and "L9" in err
