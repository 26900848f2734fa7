"""Extending qadasim: a new engine and a new PnP solver, each one class or one table row, that then
work from the Python API, the command line and a study (issue 19's walk-through).

The toy engine lights every quadrant of every LED with the same given powers; the truths are the
ratios of those powers (eqs. 1–2 by hand) and the outcome of PnP on coincident image points (no
pose, said so). The toy solver is IPPE followed by Levenberg–Marquardt; its truths are the exact
pose on exact image points and the built-in ``lm`` solver's pose on noisy ones (both are the
maximum-likelihood pose).
"""
import json
from typing import Annotated

import numpy as np
import pyarrow.parquet as pq
import pytest
from pydantic import Field

import qadasim as q
from qadasim.channel import ChannelResponse
from qadasim.cli import main
from qadasim.config import EngineOptions
from qadasim.engines import Engine, engine_names, get_engine, register_engine
from qadasim.engines.plugins import unregister_engine
from qadasim.estimate.lm import refine_lm
from qadasim.estimate.solvers import SOLVERS, Solver, get_solver, register_solver, solver_names
from qadasim.study import run_study


# --------------------------------------------------------------------------- (a) an engine
class ConstantOptions(EngineOptions):
    """The constant engine's one option."""

    quadrant_w: tuple[Annotated[float, Field(ge=0, allow_inf_nan=False)], ...] = Field(
        (1e-8, 2e-8, 3e-8, 4e-8), min_length=4, max_length=4, description="power on Q1…Q4 [W]")


class ConstantEngine(Engine):
    """Every LED puts ``quadrant_w`` on the quadrants, whatever the pose."""

    name = "constant"
    options = ConstantOptions
    summary = "the same power on every quadrant (a test engine)"

    def render(self, scene, poses, opts, log=None):
        P, L = len(poses), len(scene.leds)
        pw = np.broadcast_to(np.asarray(opts.quadrant_w, float), (P, L, 4)).copy()
        return ChannelResponse(poses=poses, led_ids=scene.led_ids, power_w=pw, current_a=0.6 * pw,
                               status=np.zeros((P, L), np.int8), direct_w=pw.copy(), engine=self.name, options=opts)


@pytest.fixture(scope="module")
def constant_engine():
    register_engine(ConstantEngine)
    yield get_engine("constant")
    unregister_engine("constant")


def test_a_registered_engine_renders_from_the_api(constant_engine):
    assert "constant" in engine_names()
    # (powers a 1 W LED can put on the receiver: 8 W would fail the conservation invariant)
    r = q.render("aparicio2021", [[0.1, 0.2, 0, 0, 0, 0]], engine="constant", quadrant_w=(1e-8, 1e-8, 3e-8, 3e-8))
    px, py = r.ratios()
    # eqs. 1–2 by hand: p_x = (Q1 + Q4 − Q2 − Q3)/ΣQ = 0, p_y = (Q1 + Q2 − Q3 − Q4)/ΣQ = −1/2
    assert np.allclose(px, 0.0) and np.allclose(py, -0.5)
    assert r.options == ConstantOptions(quadrant_w=(1e-8, 1e-8, 3e-8, 3e-8))
    with pytest.raises(q.OptionsError, match="samples"):
        q.render("aparicio2021", [[0, 0, 0, 0, 0, 0]], engine="constant", samples=4)


def test_a_registered_engine_works_from_the_cli(constant_engine, capsys):
    assert main(["render", "aparicio2021", "--pose", "0", "0", "0", "0", "0", "0", "--engine", "constant",
                 "--quadrant-w", "1e-8", "1e-8", "1e-8", "1e-8", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["engine"] == "constant" and out["poses"][0]["leds"][0]["px"] == 0.0
    # identical quadrants put every image point at the centre: no pose, and the reason says so
    assert main(["locate", "aparicio2021", "--pose", "0", "0", "0", "0", "0", "0", "--engine", "constant",
                 "--quadrant-w", "1e-8", "1e-8", "1e-8", "1e-8", "--json"]) == 0
    real = json.loads(capsys.readouterr().out)["poses"][0]["realizations"][0]
    assert not real["ok"] and "coincide" in real["reason"]
    assert main(["render", "aparicio2021", "--pose", "0", "0", "0", "0", "0", "0", "--engine", "constant",
                 "--quadrant-w", "1", "2"]) == 2
    assert "--quadrant-w" in capsys.readouterr().err


def test_a_registered_engine_runs_a_study(constant_engine, tmp_path):
    study = tmp_path / "s.toml"
    study.write_text('name = "c"\nscene = "aparicio2021"\nrealizations = 2\nalgorithms = ["lm"]\n'
                     '[poses]\npoints_m = [[0.1, 0.1, 0.0]]\n[noise]\nmode = "none"\n'
                     '[engine]\nname = "constant"\nquadrant_w = [1e-8, 1e-8, 1e-8, 1e-8]\n')
    t = pq.read_table(run_study(study, tmp_path / "out")).to_pandas()
    assert len(t) == 2 and not t["ok"].any() and t["reason"].str.contains("coincide").all()


# --------------------------------------------------------------------------- (c) a solver
def _ippe_lm(X, u, planar):
    R, t, aR, at, why = get_solver("ippe").solve(X, u, planar)
    ok = np.all(np.isfinite(t), axis=1)
    R[ok], t[ok] = refine_lm(R[ok], t[ok], X[ok], u[ok])
    return R, t, aR, at, why


@pytest.fixture(scope="module")
def ippe_lm():
    s = register_solver(Solver("ippe-lm", 4, "required", _ippe_lm, refined=True, summary="IPPE, then LM"))
    yield s
    SOLVERS.pop("ippe-lm", None)


def test_a_registered_solver_is_exact_and_maximum_likelihood(ippe_lm, random_poses):
    assert "ippe-lm" in solver_names()
    truth = random_poses(20, seed=4, tilt=0.05)
    e = q.locate("aparicio2021", truth, algorithm=["ippe-lm", "lm"], inverse="exact")
    ok = e["ippe-lm"].ok
    assert ok.mean() > 0.8 and np.array_equal(ok, e["lm"].ok)       # the same poses have 4 usable LEDs
    assert np.max(e["ippe-lm"].errors["position"][ok]) < 1e-9
    n = q.estimate("aparicio2021", truth, algorithm=["ippe-lm", "lm"], snr_db=20, realizations=3, seed=1)
    both = n["ippe-lm"].ok & n["lm"].ok
    assert both.mean() > 0.9
    d = np.abs(n["ippe-lm"].poses[both] - n["lm"].poses[both])
    assert np.median(d[:, :3]) < 1e-9          # the same minimum of the reprojection error


def test_a_registered_solver_works_from_the_cli_and_a_study(ippe_lm, tmp_path, capsys):
    assert main(["locate", "aparicio2021", "--pose", "0.3", "0.2", "0", "0", "0", "10", "--algorithm", "ippe-lm",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["algorithm"] == "ippe-lm"
    study = tmp_path / "s.toml"
    study.write_text('name = "s"\nscene = "aparicio2021"\nrealizations = 3\nalgorithms = ["ippe-lm", "ippe"]\n'
                     '[poses]\npoints_m = [[0.3, 0.2, 0.0]]\n[noise]\nmode = "snr"\nsnr_db = [30.0]\n')
    t = pq.read_table(run_study(study, tmp_path / "out")).to_pandas()
    assert set(t["algorithm"]) == {"ippe-lm", "ippe"} and t["ok"].all()
    study.write_text(study.read_text().replace('"ippe-lm", "ippe"', '"nope"'))
    with pytest.raises(q.StudyError, match="nope"):
        run_study(study, tmp_path / "out2")


# --------------------------------------------------------------------------- (b) an aperture shape
TRI_TOML = """
name = "triangle"
[[leds]]
id = "L1"
position_m = [0.0, 0.0, 3.0]
code = 0
[[leds]]
id = "L2"
position_m = [1.0, 0.0, 3.0]
code = 1
[[leds]]
id = "L3"
position_m = [1.0, 1.0, 3.0]
code = 2
[[leds]]
id = "L4"
position_m = [0.0, 1.0, 3.0]
code = 3
[receiver]
type = "qada"
[receiver.diode]
gap_um = 0.0
[receiver.aperture]
{aperture}
"""


@pytest.fixture(scope="module")
def triangle():
    from typing import Literal

    from qadasim.config import APERTURE_SHAPES, Aperture, register_shape
    from qadasim.config.units import MM

    @register_shape
    class TriangleHole(Aperture):
        """An equilateral triangle of side ``side_mm``, apex towards +y, centroid at the centre."""

        shape: Literal["triangle"] = "triangle"
        side_mm: float = Field(2.5, gt=0)

        @property
        def side(self):
            return self.side_mm * MM

        def outline(self, bottom=False):
            s = self.side
            h = s * np.sqrt(3) / 2
            return np.array([[-s / 2, -h / 3], [s / 2, -h / 3], [0.0, 2 * h / 3]])

    yield TriangleHole
    APERTURE_SHAPES.pop("triangle")


def test_a_registered_shape_renders_its_closed_form(triangle, tmp_path):
    sc = q.load_scene(_tri_scene(tmp_path, 'shape = "triangle"\nside_mm = 2.5'))
    assert type(sc.receiver.aperture) is triangle
    # the LED straight above: the spot is the hole itself, whole on the diode, its centroid at the
    # centre; above y = 0 lies the similar triangle of 2/3 the height, so p_x = 0 and
    # p_y = (4/9 − 5/9) = −1/9
    r = q.render(sc, [[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
    px, py = r.ratios()
    assert px[0, 0] == pytest.approx(0.0, abs=1e-12) and py[0, 0] == pytest.approx(-1 / 9, rel=1e-9)
    e = 0.5 * 2 / (2 * np.pi) / 3.0 ** 2                       # Lambertian m = 1: P (m+1)/(2π) / d²
    assert r.power_w[0, 0].sum() == pytest.approx(e * np.sqrt(3) / 4 * 2.5e-3 ** 2, rel=1e-9)
    # the built-in polygon shape with the same outline gives the same light
    verts = ", ".join(f"[{x!r}, {y!r}]" for x, y in _tri_vertices(2.5))
    poly = q.load_scene(_tri_scene(tmp_path, f'shape = "polygon"\nvertices_mm = [{verts}]'))
    np.testing.assert_allclose(q.render(poly, r.poses).power_w, r.power_w, rtol=1e-12)


def test_a_registered_shape_is_ray_traced(triangle, tmp_path, backend):
    sc = q.load_scene(_tri_scene(tmp_path, 'shape = "triangle"\nside_mm = 2.5'))
    poses = [[0.2, 0.3, 0.0, 0.0, 0.0, 0.3], [0.9, -0.2, 0.0, 0.1, -0.1, 2.0]]
    an = q.render(sc, poses)
    rt = q.render(sc, poses, engine="raytrace", samples=16384, replicas=16, source="parallel")
    z = (rt.power_w - an.power_w) / np.maximum(rt.stderr_w, 1e-30)
    assert np.all(np.abs(z) < 5), z


def test_a_registered_shape_from_the_cli_and_a_study(triangle, tmp_path, capsys):
    scene = _tri_scene(tmp_path, 'shape = "triangle"\nside_mm = 2.5')
    assert main(["locate", str(scene), "--pose", "0.4", "0.3", "0", "0", "0", "20", "--algorithm", "lm",
                 "--inverse", "exact", "--json"]) == 0
    real = json.loads(capsys.readouterr().out)["poses"][0]["realizations"][0]
    assert real["ok"] and real["error"]["position_m"] < 1e-9
    study = tmp_path / "s.toml"
    study.write_text(f'name = "t"\nscene = "{scene}"\nrealizations = 2\nalgorithms = ["lm"]\ninverse = "exact"\n'
                     '[poses]\npoints_m = [[0.4, 0.3, 0.0]]\n[noise]\nmode = "none"\n')
    t = pq.read_table(run_study(study, tmp_path / "out")).to_pandas()
    assert t["ok"].all() and t["err_position_m"].max() < 5e-3      # noise-free, but through the 12-bit ADC


def _tri_vertices(s):
    h = s * np.sqrt(3) / 2
    return [(-s / 2, float(-h / 3)), (s / 2, float(-h / 3)), (0.0, float(2 * h / 3))]


def _tri_scene(tmp_path, aperture: str):
    p = tmp_path / f"tri{abs(hash(aperture))}.toml"
    p.write_text(TRI_TOML.format(aperture=aperture))
    return p
