"""A designer's own room, end to end, as the README tells a new user to go (issue 22.1): the
bundled office (scenes/office.toml: 4 × 3 × 2.8 m, LEDs from a corner, a cabinet and a desk,
1 W/m² ambient, coverage holes) through the CLI — a study with its report, ``validate --quick``,
``design --quick`` with ``--write-scene``, ``preview`` and the exports — and every page opened in
headless Chromium. With $QADASIM_SCREENSHOTS set (e.g. docs/screenshots) the pages' screenshots
are written there as office_{study,validate,design}_report.png.

The checks are the workflow's promises, each against a truth the page does not compute: the
room's furniture is seen (poses inside the cabinet get no LED, the ray tracer is the engine a
furnished room gets), the pages load with every image, the written design scene locates a
receiver where it is, the exports hold the study's own table."""
from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from qadasim.cli import main
from qadasim.config import REPO_ROOT, load_scene

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "report"))
from chromium import chromium, inspect_page  # noqa: E402

OFFICE = REPO_ROOT / "scenes" / "office.toml"
#: the bundled office study (scenes/studies/office.toml) made small: a 0.6 m grid, the ray tracer at
#: low sample counts (the chain's physics is tested elsewhere; here the workflow)
STUDY = f"""
name = "office-workflow"
scene = "{OFFICE}"
realizations = 3
algorithms = ["lm"]
inverse = "exact"
requirement_m = 0.10
seed = 1
chunk_poses = 20
[poses]
grid = {{ x_m = [0.2, 3.8], y_m = [0.2, 2.8], step_m = 0.6, z_m = 0.0 }}
[noise]
mode = "physical"
[engine]
samples = 1024
paths = 64
"""

pytestmark = [pytest.mark.raytrace, pytest.mark.slow]    # minutes of end to end: CI runs it


def _raytracer() -> str | None:
    try:
        from qadasim.engines.raytrace import configure

        configure()
    except Exception as e:  # noqa: BLE001 — no usable Mitsuba/LLVM here
        return str(e)
    return None


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """The workflow's outputs: {"study": DIR, "validate": DIR, "design": DIR, "scene": FILE, …}."""
    if why := _raytracer():
        pytest.skip(f"ray tracer unavailable: {why}")
    root = tmp_path_factory.mktemp("office")
    os.environ["QADASIM_PROBES_DIR"] = str(root / "probes")
    (root / "study.toml").write_text(STUDY)
    out = {"root": root}
    assert main(["study", str(root / "study.toml"), "--out", str(root / "study"), "--report", "--quiet"]) == 0
    out["study"] = root / "study"
    return out


def _page_ok(index: Path, name: str, tmp_path: Path) -> dict:
    shot = tmp_path / f"{name}.png"
    r = inspect_page(index, shot)
    assert r["errors"] == [], r["errors"]
    assert r["images"], "the page shows its figures"
    assert [i["src"] for i in r["images"] if not (i["complete"] and i["width"] > 0)] == []
    assert not any(r["pre_tables"])
    assert shot.stat().st_size > 20_000
    dest = os.environ.get("QADASIM_SCREENSHOTS")
    if dest:
        Path(dest).mkdir(parents=True, exist_ok=True)
        shutil.copy(shot, Path(dest) / f"office_{name}_report.png")
    return r


def test_the_study_sees_the_furniture_and_its_page_renders(run, tmp_path):
    study = run["study"]
    t = pq.read_table(study / "results.parquet").to_pandas()
    scene = load_scene(OFFICE)
    # a pose inside the cabinet or the desk (solid boxes, bounds from their meshes) sees no LED
    inside = np.zeros(len(t), bool)
    for m in scene.room.meshes:
        lo, hi = m.bounds()
        inside |= ((t["x_true_m"] > lo[0]) & (t["x_true_m"] < hi[0]) & (t["y_true_m"] > lo[1])
                   & (t["y_true_m"] < hi[1])).to_numpy()
    assert inside.sum() == 3 * 4 and not t.loc[inside, "ok"].any()     # 4 grid poses inside, 3 realizations
    # at (0.2, 0.2) m the desk (0.3 m away in y, 0.75 m tall) hides every ceiling LED: the line to
    # the nearest, (1.0, 0.8, 2.8) m, crosses y = 0.3 m at z = 2.8·0.1/0.6 = 0.47 m, above the desk
    corner = (t["x_true_m"] == 0.2) & (t["y_true_m"] == 0.2)
    assert corner.any() and not t.loc[corner, "ok"].any()
    lit = t["reflected_over_direct"].dropna()
    assert len(lit) > 20 * 3 and (lit > 0.1).all()                   # the ray tracer, walls at ρ 0.7
    rep = study / "report"
    doc = json.loads((rep / "summary.json").read_text())
    assert doc["paper_comparison"] == [] and doc["coverage"]["lm"]["requirement_m"] == pytest.approx(0.1)
    html = (rep / "index.html").read_text()
    assert "Against the paper" not in html and "office_cabinet.obj" in html and "raytrace" in html
    if chromium() is None:
        pytest.skip("needs Debian's chromium (scripts/setup.sh installs it)")
    assert _page_ok(rep / "index.html", "study", tmp_path)["tables"] >= 2


def test_exports_hold_the_studys_table(run, tmp_path):
    from scipy.io import loadmat

    study = run["study"]
    t = pq.read_table(study / "results.parquet").to_pandas()
    for fmt in ("h5", "mat", "csv"):
        assert main(["export", str(study), "--format", fmt, "--out", str(tmp_path / "t"), "--quiet"]) == 0
    m = loadmat(tmp_path / "t.mat", simplify_cells=True)
    np.testing.assert_array_equal(m["err_position_m"], t["err_position_m"].to_numpy())
    assert len((tmp_path / "t.csv").read_text().splitlines()) == len(t) + 2           # header and units rows


def test_validate_quick_in_the_furnished_room(run, tmp_path):
    out = run["root"] / "validate"
    assert main(["validate", str(OFFICE), "--quick", "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["raytrace"]["grid"]["direct_vs_analytic"]["shadowed_pairs"] > 0      # the cabinet and desk shadow
    if chromium() is None:
        pytest.skip("needs Debian's chromium (scripts/setup.sh installs it)")
    _page_ok(out / "index.html", "validate", tmp_path)


def test_design_quick_writes_a_scene_that_locates(run, tmp_path, capsys):
    from qadasim.pipeline import locate

    out = run["root"] / "design"
    f = run["root"] / "office-design.toml"
    assert main(["design", str(OFFICE), "--vary", "aperture.side=2..3.5mm", "--vary", "aperture.height=2..3mm",
                 "--steps", "3", "--quick", "--realizations", "2", "--out", str(out), "--write-scene", str(f),
                 "--quiet"]) == 0
    s = json.loads((out / "design.json").read_text())
    # the furniture is beyond the light probes: judged in free space, said in one line
    assert s["room"] is None and any("beyond the light probes" in c for c in s["conclusions"])
    best = load_scene(f)
    assert best.room is not None and best.calibration.fitted
    truth = np.array([[1.6, 1.2, 0.0, 0.0, 0.0, 0.4]])                 # between the LEDs, every one lit
    e = locate(best, truth, algorithm="lm", inverse="exact")
    assert np.abs(e.poses[..., :3] - truth[:, :3]).max() < 1e-6
    if chromium() is None:
        pytest.skip("needs Debian's chromium (scripts/setup.sh installs it)")
    r = _page_ok(out / "index.html", "design", tmp_path)
    assert r["tables"] >= 3


def test_preview_draws_the_room(run):
    out = run["root"] / "preview"
    assert main(["preview", str(OFFICE), "--out", str(out), "--quiet"]) == 0
    pngs = sorted(out.glob("*.png"))
    assert pngs and all(p.stat().st_size > 10_000 for p in pngs)
