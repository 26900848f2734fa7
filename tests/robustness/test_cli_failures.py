"""Every expected failure of the command line is one line ``qadasim <cmd>: error: …`` with exit code 2,
found before any work (issue 15, groups 4, 5, 8, 9, 10 and 11): CSV inputs, output paths,
resource limits, photodiode scenes, calibration and reports."""
import json
import os

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import qadasim as q

from robustkit import assert_one_line_error, bundled_scene, to_toml

POSE = ["--pose", 0.3, 0.2, 0, 0, 0, 30]
POSES_HEAD = "x,y,z,alpha_deg,beta_deg,gamma_deg\n"
CAL_HEAD = "x,y,z,alpha_deg,beta_deg,gamma_deg,led,px,py\n"


def _file(tmp_path, name, content):
    p = tmp_path / name
    p.write_bytes(content if isinstance(content, bytes) else content.encode())
    return p


# ------------------------------------------------------------------ CSV inputs: encoding, rows, finite values
@pytest.mark.parametrize("content, needles", [
    (POSES_HEAD + "0,0,0,0,0,nan\n", ["line 2", "gamma_deg", "finite"]),
    (POSES_HEAD + "0,0,0,0,0,0\n1,1,inf,0,0,0\n", ["line 3", "z", "finite"]),
    (POSES_HEAD + "0,0,0,0\n", ["line 2", "4 fields", "6"]),
    (POSES_HEAD + "0,0,0,0,0,0,7\n", ["line 2", "7 fields"]),
    (POSES_HEAD + "0,0,zero,0,0,0\n", ["line 2", "'zero' is not a number"]),
    (POSES_HEAD.encode() + b"0,0,0,0,0,\xe9\n", ["line 2", "not UTF-8"]),                    # Latin-1
    (bytes(range(256)) * 4, ["not UTF-8"]),                                                   # binary
    (POSES_HEAD.encode() + b"0,0,0\x00,0,0,0\n", ["line 2", "NUL"]),
    (POSES_HEAD, ["no data rows"]),
    ("", ["empty file"]),
    ("x,y,z\n0,0,0\n", ["missing column", "alpha_deg"]),
    ("x,x,y,z,alpha_deg,beta_deg,gamma_deg\n0,0,0,0,0,0,0\n", ["given twice"]),
])
def test_bad_poses_csv(tmp_path, cli, content, needles):
    assert_one_line_error(cli("render", "aparicio2021", "--poses", _file(tmp_path, "p.csv", content)), "render",
                          "--poses", *needles)


def test_poses_csv_with_a_bom_blank_lines_and_crlf(tmp_path, cli):
    p = _file(tmp_path, "p.csv", "\ufeff" + POSES_HEAD.replace("\n", "\r\n") + "\r\n0.3,0.2,0,0,0,30\r\n\r\n")
    code, out, _ = cli("render", "aparicio2021", "--poses", p, "--json")
    assert code == 0 and json.loads(out)["poses"][0]["pose"]["gamma_deg"] == pytest.approx(30)


def _image_points_csv(tmp_path, rows):
    return _file(tmp_path, "img.csv", "pose_id,led,x_r,y_r\n" + "".join(f"{a},{b},{c},{d}\n" for a, b, c, d in rows))


@pytest.mark.parametrize("rows, needles", [
    ([("p", "L1", "nan", 0)], ["line 2", "x_r", "finite"]),
    ([("p", "L1", 0, 0), ("p", "L9", 0, 0)], ["line 3", "L9"]),
    ([("p", "L1", 0, 0), ("p", "L1", 1e-4, 0)], ["line 3", "twice"]),
])
def test_bad_image_points_csv(tmp_path, cli, rows, needles):
    assert_one_line_error(cli("solve", "aparicio2021", "--image-points", _image_points_csv(tmp_path, rows)),
                          "solve", "--image-points", *needles)


def test_bad_calibration_csv(tmp_path, cli):
    for content, needles in [(CAL_HEAD, ["no data rows"]),                           # header only
                             (CAL_HEAD + "0,0,0,0,0,0,L1,0.1\n", ["line 2", "8 fields"]),
                             (CAL_HEAD + "0,0,0,0,0,0,L1,0.1,nan\n", ["line 2", "py"]),
                             (CAL_HEAD + "0,0,0,0,0,0,L1,1.5,0\n", ["line 2", "[−1, 1]"])]:
        assert_one_line_error(cli("calibrate", "aparicio2021", "--data", _file(tmp_path, "c.csv", content)),
                              "calibrate", "--data", *needles)


def _calibration_rows(sc, poses, px, py):
    lines = [CAL_HEAD]
    for p, a, b in zip(poses, px, py):
        for k, lid in enumerate(sc.led_ids):
            lines.append(f"{p[0]},{p[1]},{p[2]},{np.degrees(p[3])},{np.degrees(p[4])},{np.degrees(p[5])},"
                         f"{lid},{float(a[k])!r},{float(b[k])!r}\n")
    return "".join(lines)


def test_calibration_refuses_an_underdetermined_problem(tmp_path, cli):
    sc = q.load_scene("aparicio2021")
    rng = np.random.default_rng(1)
    poses = np.c_[rng.uniform(-1, 1, (20, 2)), np.zeros(20), np.zeros((20, 2)), rng.uniform(0, 6, 20)]
    const = np.full((20, 4), 0.1)                                  # ratios that do not follow the points
    f = _file(tmp_path, "c.csv", _calibration_rows(sc, poses, const, const))
    assert_one_line_error(cli("calibrate", "aparicio2021", "--data", f), "calibrate", "underdetermined")
    one = np.tile(poses[:1], (20, 1))                              # one pose repeated: 4 distinct points
    px, py = q.render(sc, one).ratios()
    f = _file(tmp_path, "c1.csv", _calibration_rows(sc, one[:1], px[:1], py[:1]))  # 4 points, 1 pose
    code, out, err = cli("calibrate", "aparicio2021", "--data", f, "--json")
    assert code == 0, err                                           # 4 points spread enough: a fit
    px, py = q.render(sc, poses).ratios()                         # a proper data set recovers λ = l/(l−g)
    f = _file(tmp_path, "c2.csv", _calibration_rows(sc, poses, px, py))
    code, out, _ = cli("calibrate", "aparicio2021", "--data", f, "--json")
    fit = json.loads(out)["fit"]
    assert code == 0 and fit["focal_scale"] == pytest.approx((2.75 - 0.042) / 2.75, rel=1e-9)


def test_calibration_with_too_few_points_is_a_clean_error(tmp_path, cli):
    sc = q.load_scene("aparicio2021")
    P = np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
    px, py = q.render(sc, P).ratios()
    lines = _calibration_rows(sc, P, px, py).splitlines(keepends=True)[:3]        # 2 points
    f = _file(tmp_path, "c.csv", "".join(lines))
    assert_one_line_error(cli("calibrate", "aparicio2021", "--data", f), "calibrate", "only 2 usable points")


# ------------------------------------------------------------------ group 9: output paths before the work
def test_output_paths_are_checked_before_the_work(tmp_path, cli):
    f = _file(tmp_path, "afile", "x")
    img = _image_points_csv(tmp_path, [("p", "L1", 0, 0)])
    cases = [
        (("render", "aparicio2021", *POSE, "--engine", "raytrace", "--out", tmp_path / "nonexist" / "r.json"),
         "render", "--out"),
        (("render", "aparicio2021", *POSE, "--out", tmp_path), "render", "directory"),
        (("solve", "aparicio2021", "--image-points", img, "--out", tmp_path), "solve", "--out"),
        (("estimate", "aparicio2021", *POSE, "--plot", tmp_path / "missing" / "a.png"), "estimate", "--plot"),
        (("study", "quick", "--out", f), "study", "--out"),
        (("study", "quick", "--out", f / "sub"), "study", "--out"),
        (("preview", "aparicio2021", "--out", f), "preview", "--out"),
        (("validate", "aparicio2021", "--out", f), "validate", "--out"),
        (("design", "aparicio2021", "--vary", "aperture.side=2..3mm", "--out", f), "design", "--out"),
    ]
    for argv, cmd, needle in cases:
        assert_one_line_error(cli(*argv), cmd, needle)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "img.csv"]      # nothing written


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes anywhere")
def test_unwritable_output_folder(tmp_path, cli):  # pragma: no cover - CI runs as root
    d = tmp_path / "ro"
    d.mkdir(mode=0o500)
    assert_one_line_error(cli("render", "aparicio2021", *POSE, "--out", d / "r.json"), "render", "not writable")


# ------------------------------------------------------------------ group 10: resource limits
@pytest.mark.parametrize("argv, cmd, needle", [
    (("calibrate", "aparicio2021", "--simulate", 100_000_000), "calibrate", "--simulate"),
    (("render", "aparicio2021", *POSE, "--engine", "raytrace", "--samples", 99_999_999_999), "render", "--samples"),
    (("render", "aparicio2021", *POSE, "--engine", "raytrace", "--paths", 10**9), "render", "--paths"),
    (("render", "aparicio2021", *POSE, "--engine", "raytrace", "--photons", 10**9), "render", "--photons"),
    (("render", "aparicio2021-room", *POSE, "--engine", "raytrace", "--cir-bin-s", 1e-18), "render", "--cir-bin-s"),
    (("render", "aparicio2021-room", *POSE, "--engine", "raytrace", "--bounces", 1000), "render", "bounces"),
    (("estimate", "aparicio2021", *POSE, "--realizations", 10**9), "estimate", "realizations"),
])
def test_runaway_options_are_refused_before_the_run(cli, argv, cmd, needle):
    assert_one_line_error(cli(*argv), cmd, needle)


def test_runaway_signal_settings_and_grids(tmp_path, cli):
    d = bundled_scene()
    d["signal"]["samples_per_chip"] = 100_000
    p = tmp_path / "s.toml"
    p.write_text(to_toml(d))
    assert_one_line_error(cli("estimate", p, *POSE), "estimate", "signal.samples_per_chip")
    d = bundled_scene()
    d["grid"]["step_m"] = 1e-6
    p.write_text(to_toml(d))
    assert_one_line_error(cli("scene", p), "scene", "grid.step_m")


def test_memory_estimate_names_the_option(monkeypatch, cli):
    monkeypatch.setenv("QADASIM_MEMORY_BYTES", str(2**20))          # a 1 MiB machine
    assert_one_line_error(cli("estimate", "aparicio2021", *POSE, "--realizations", 5000), "estimate",
                          "memory", "realizations")
    monkeypatch.setenv("QADASIM_MEMORY_BYTES", str(2**30))
    assert cli("estimate", "aparicio2021", *POSE, "--realizations", 2)[0] == 0


# ------------------------------------------------------------------ groups 8 and 11: deep errors, meaningless results
@pytest.fixture
def photodiode(tmp_path):
    d = bundled_scene()
    d["receiver"] = {"type": "photodiode"}
    d.pop("calibration")
    p = tmp_path / "pd.toml"
    p.write_text(to_toml(d))
    return p


@pytest.mark.parametrize("argv, cmd", [
    (("locate", "{pd}", *POSE), "locate"),
    (("estimate", "{pd}", *POSE, "--realizations", 2), "estimate"),
    (("preview", "{pd}", "--out", "{tmp}/prev"), "preview"),
    (("calibrate", "{pd}", "--simulate", 10), "calibrate"),
])
def test_photodiode_scenes_say_why(photodiode, tmp_path, cli, argv, cmd):
    argv = [str(a).format(pd=photodiode, tmp=tmp_path) for a in argv]
    code, out, err = cli(*argv)
    assert_one_line_error((code, out, err), cmd, "photodiode")
    assert not (tmp_path / "prev").exists()


def test_photodiode_renders_with_the_analytic_engine(photodiode, cli):
    code, out, _ = cli("render", photodiode, *POSE, "--json")
    leds = json.loads(out)["poses"][0]["leds"]
    assert code == 0 and all(l["status"] == "ok" and l["px"] is None for l in leds)


@pytest.mark.parametrize("pose, status", [((5, 5, 0), "outside_room"), ((0, 0, -0.5), "outside_room"),
                                          ((0.9, -0.9, 0), "ok"), ((0.3, 0.2, 1.0), "ok")])
def test_receiver_outside_the_room_is_flagged(cli, pose, status):
    # the bundled room is the box [−1, 1] × [−1, 1] × [0, 3.4] m: a geometric fact, not the code's
    # (the line-of-sight engine: the flag is the same whatever the engine, test_outside_room_raytrace)
    code, out, _ = cli("render", "aparicio2021-room", "--pose", *pose, 0, 0, 0, "--engine", "analytic", "--json")
    assert code == 0 and {l["status"] for l in json.loads(out)["poses"][0]["leds"]} == {status}
    code, out, _ = cli("locate", "aparicio2021-room", "--pose", *pose, 0, 0, 0, "--engine", "analytic", "--json")
    r = json.loads(out)["poses"][0]["realizations"][0]
    assert r["ok"] is (status == "ok") and (status == "ok" or "outside_room" in r["reason"])


def test_outside_room_in_the_api_for_both_engines():
    room = q.load_scene("aparicio2021-room")
    r = q.render(room, [[5, 5, 0, 0, 0, 0], [0.2, 0.1, 0, 0, 0, 0]])
    assert (r.status[0] == q.channel.STATUS_CODE["outside_room"]).all() and r.ok[1].all()
    from qadasim.engines import flag_outside_room
    fake = q.ChannelResponse(poses=[[0, 0, -1, 0, 0, 0]], led_ids=room.led_ids, power_w=np.ones((1, 4, 4)),
                             current_a=np.ones((1, 4, 4)), status=np.zeros((1, 4), np.int8),
                             direct_w=np.ones((1, 4, 4)), engine="raytrace")
    assert not flag_outside_room(room, fake).ok.any()          # the ray tracer's responses get the same flag


@pytest.mark.parametrize("argv, cmd, needle", [
    (("estimate", "aparicio2021", *POSE, "--snr-db", "nan"), "estimate", "--snr-db"),
    (("estimate", "aparicio2021", *POSE, "--snr-db", "inf"), "estimate", "--snr-db"),
    (("render", "aparicio2021", "--pose", 0, 0, "nan", 0, 0, 0), "render", "--pose"),
    (("render", "aparicio2021", *POSE, "--engine", "raytrace", "--samples", 1), "render", "--samples"),
    (("render", "aparicio2021", *POSE, "--engine", "raytrace", "--cir-bin-s", 0), "render", "--cir-bin-s"),
    (("render", "aparicio2021", *POSE, "--engine", "raytrace", "--cir-bin-s", "nan"), "render", "--cir-bin-s"),
    (("render", "aparicio2021", *POSE, "--bogus"), "render", "--bogus"),
    (("report", "{tmp}"), "report", "no results.parquet"),
])
def test_deep_errors_are_one_line(tmp_path, cli, argv, cmd, needle):
    assert_one_line_error(cli(*[str(a).format(tmp=tmp_path) for a in argv]), cmd, needle)


@pytest.mark.parametrize("content, needle", [(b"\x00\x01\x02\xff\xfe binary", "UTF-8"),
                                             ("name = 'é'".encode("latin-1"), "UTF-8"),
                                             (b"[[leds]\nid=", "not valid TOML")])
def test_binary_and_latin1_toml(tmp_path, cli, content, needle):
    p = _file(tmp_path, "s.toml", content)
    assert_one_line_error(cli("scene", p), "scene", needle)
    p = _file(tmp_path, "st.toml", content)
    assert_one_line_error(cli("study", p, "--out", tmp_path / "o"), "study", needle)
    assert not (tmp_path / "o").exists()


def _fake_table(path, columns):
    pq.write_table(pa.table({c: pa.array([1.0]) for c in columns}), path)


def test_report_refuses_corrupt_or_foreign_tables_and_absent_angles(tmp_path, cli):
    d = tmp_path / "r"
    d.mkdir()
    (d / "results.parquet").write_bytes(b"PAR1 not really")
    assert_one_line_error(cli("report", d), "report", "not a readable Parquet")
    _fake_table(d / "results.parquet", ["a", "b"])
    assert_one_line_error(cli("report", d), "report", "not a qadasim study table")
    study = tmp_path / "tiny.toml"
    study.write_text('name = "tiny"\nscene = "aparicio2021"\nrealizations = 2\n'
                     '[poses]\npoints_m = [[0.2, 0.1, 0.0]]\ngamma_deg = [0.0, 120.0]\n')
    out = tmp_path / "run"
    assert cli("study", study, "--out", out)[0] == 0
    assert_one_line_error(cli("report", out, "--gamma-deg", 45), "report", "--gamma-deg", "45", "0, 120")
    assert not (out / "report").exists()
