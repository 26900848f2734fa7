"""A study in a room of one's own: its page is written in the user's terms (no paper section unless
it is the paper's scene; the noise model, room and furniture in the settings; the linear range,
the light, the error's parts and a coverage requirement in the conclusions and on maps), it never
crashes on a cell without a pose, and its table exports with units (issue 22, points 1, 4, 5, 10)."""
import json

import h5py
import numpy as np
import pyarrow.parquet as pq
import pytest
from scipy.io import loadmat

from qadasim.cli import main
from qadasim.config import REPO_ROOT
from qadasim.plots import svg
from qadasim.study import run_study
from qadasim.study.store import read_dataframe, to_xarray

CAB = REPO_ROOT / "assets" / "furniture" / "cabinet.obj"
OFFICE = f"""
name = "office"
description = "a 4 x 3 m office, LEDs from a corner, a cabinet"
[[leds]]
id = "A"
position_m = [1.0, 1.0, 2.8]
code = 0
[[leds]]
id = "B"
position_m = [3.0, 1.0, 2.8]
code = 1
[[leds]]
id = "C"
position_m = [3.0, 2.0, 2.8]
code = 2
[[leds]]
id = "D"
position_m = [1.0, 2.0, 2.8]
code = 3
[room]
kind = "box"
size_m = [4.0, 3.0, 2.8]
center_m = [2.0, 1.5]
[room.materials]
walls = {{ bsdf = "diffuse", reflectance = 0.7 }}
floor = {{ bsdf = "diffuse", reflectance = 0.2 }}
[[room.meshes]]
file = "{CAB}"
translate_m = [2.8, 2.55, 0.0]
[receiver]
type = "qada"
[signal.noise]
mode = "physical"
ambient_w_m2 = 1.0
"""
STUDY = """
name = "office-floor"
scene = "office.toml"
realizations = 3
algorithms = ["lm"]
requirement_m = 0.3
chunk_poses = 40
[poses]
grid = {{ x_m = [0.5, 3.5], y_m = [0.5, 2.5], step_m = 0.5, z_m = 0.0 }}
[noise]
mode = "physical"
[engine]
name = "{engine}"
"""


@pytest.fixture(scope="module")
def office_study(tmp_path_factory):
    d = tmp_path_factory.mktemp("office")
    (d / "office.toml").write_text(OFFICE)
    (d / "s.toml").write_text(STUDY.format(engine="analytic"))
    run_study(d / "s.toml", d / "out")
    return d / "out"


def test_the_page_speaks_of_the_users_room(office_study, capsys):
    assert main(["report", str(office_study), "--quiet"]) == 0
    rep = office_study / "report"
    doc = json.loads((rep / "summary.json").read_text())
    assert doc["paper_comparison"] == []                                  # not the paper's scene
    html = (rep / "index.html").read_text()
    assert "Against the paper" not in html and "paper (§5)" not in (rep / "cdf_lm.svg").read_text()
    assert "ambient 1 W/m²" in html and "cabinet.obj" in html and "ρ 0.7" in html and "ρ 0.2" in html
    assert "line of sight only" in html                                 # a room, but an analytic study
    q = doc["quality"]
    assert 0 <= q["linear_all_fraction"] <= 1 and f"{100 * q['linear_all_fraction']:.3g} % of the poses" in html
    cov = doc["coverage"]["lm"]
    assert cov["requirement_m"] == 0.3 and cov["poses"] == 35
    t = pq.read_table(office_study / "results.parquet").to_pandas()
    per_pose = t.groupby("pose_id").apply(lambda g: ((g["ok"]) & (g["err_position_m"] <= 0.3)).mean() >= 0.9,
                                          include_groups=False)
    assert cov["covered_fraction"] == pytest.approx(per_pose.mean())     # the definition, from the table itself
    cover = (rep / "map_coverage.svg").read_text()
    assert "<title>A</title>" in cover and "room walls" in cover and "cabinet.obj" in cover   # LEDs, walls, furniture


def test_rows_count_the_leds_outside_the_linear_range(office_study):
    t = pq.read_table(office_study / "results.parquet").to_pandas()
    for c in ("n_nonlinear", "n_missed", "n_clipped", "reflected_over_direct"):
        assert c in t.columns, c
    assert t["n_nonlinear"].between(0, 4).all() and t["n_nonlinear"].max() > 0           # far from the LEDs
    # the count is geometry: the same for every realization of a pose
    assert (t.groupby("pose_id")["n_nonlinear"].nunique() == 1).all()
    assert (t["reflected_over_direct"] == 0).all()                                        # line of sight only


def test_a_requirement_given_to_the_report_and_a_study_without_snr_levels(office_study):
    assert main(["report", str(office_study), "--requirement", "5cm", "--quiet"]) == 0
    doc = json.loads((office_study / "report" / "summary.json").read_text())
    assert doc["coverage"]["lm"]["requirement_m"] == pytest.approx(0.05)
    with pytest.raises(SystemExit) as e:                                                   # no unit: refused
        main(["report", str(office_study), "--requirement", "5", "--quiet"])
    assert e.value.code == 2
    ds = to_xarray(read_dataframe(office_study))                     # physical noise: no snr dim (was a crash)
    assert "snr" not in ds.dims and ds["gain_v_per_a"].attrs["units"] == "V/A"


def test_exports_carry_units_and_the_whole_table(office_study, tmp_path):
    t = pq.read_table(office_study / "results.parquet").to_pandas()
    for suf in (".h5", ".mat", ".csv"):
        assert main(["export", str(office_study), "--out", str(tmp_path / f"t{suf}"), "--quiet"]) == 0
    with h5py.File(tmp_path / "t.h5") as f:
        np.testing.assert_array_equal(f["err_position_m"][()], t["err_position_m"].to_numpy())
        assert f["err_position_m"].attrs["units"] == "m" and json.loads(f.attrs["study"])["name"] == "office-floor"
    m = loadmat(tmp_path / "t.mat", simplify_cells=True)
    np.testing.assert_array_equal(m["pose_id"], t["pose_id"].to_numpy())
    assert m["units"]["gain_v_per_a"] == "V/A"
    lines = (tmp_path / "t.csv").read_text().splitlines()
    assert lines[0].split(",")[:2] == ["pose_id", "x_true_m"] and lines[1].split(",")[:2] == ["1", "m"]
    assert len(lines) == len(t) + 2
    assert main(["export", str(office_study), "--out", str(tmp_path / "t.xls")]) == 2
    assert main(["export", str(office_study), "--out", str(tmp_path / "m"), "--format", "mat", "--quiet"]) == 0
    assert loadmat(tmp_path / "m.mat", simplify_cells=True)["units"]["err_position_m"] == "m"


def test_a_map_cell_without_a_pose_is_grey_not_a_crash():
    v = np.array([[1.0, np.nan], [np.nan, 3.0]])
    out = svg.heatmap_grid([[("p", np.array([0.0, 1.0]), np.array([0.0, 1.0]), v)]], svg.Scale.of(v), "u", "t")
    assert out.count("#cccccc") == 2
