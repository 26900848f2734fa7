"""Room self-calibration (issue 21.3): the reflectances fitted to a calibration walk.

Truths: the scene's own reflectances (an independent number, given in its file), recovered from a
walk rendered with them, the fit started 0.1 off; the walk's errors (too short, all at one point)
are one line naming the poses; the fitted scene written by the CLI reads back with the fitted ρ."""
import json

import numpy as np
import pytest

import qadasim as q
from qadasim.analysis.calibration import simulate_room_calibration, walk
from qadasim.cli import main
from qadasim.errors import InputError
from qadasim.estimate.roomaware import room_model
from qadasim.estimate.roomcal import fisher, fit_room
from qadasim.pipeline import locate

TINY = dict(probe_step_m=0.5, directions=32, degree=8, replicas=2)
TINY_FLAGS = ["--probe-step-m", "0.5", "--directions", "32", "--degree", "8", "--replicas", "2"]
SC = q.load_scene("aparicio2021-room")
TRUTH = np.array([0.8, 0.8, 0.3])          # the scene file's walls, ceiling, floor


@pytest.fixture(scope="module")
def probe_dir(tmp_path_factory):
    """One probe cache for the module: the walks share their room models."""
    d = tmp_path_factory.mktemp("probes")
    mp = pytest.MonkeyPatch()
    mp.setenv("QADASIM_PROBES_DIR", str(d))
    yield d
    mp.undo()


def test_noise_free_walk_recovers_the_scenes_reflectances(backend, probe_dir):
    r = simulate_room_calibration(SC, 12, seed=3, start_offset=0.1, options=TINY)
    f = r.fit
    assert r.truth == tuple(TRUTH) and np.allclose(f.start, TRUTH + 0.1)
    assert np.abs(f.rho - TRUTH).max() < 1e-3, f.rho
    assert f.converged and f.n_poses == 12 and f.n_rows == 48 and f.dof == 2 * 48 - 3
    assert f.rms < 1e-5                                  # the same model: only the fit's tolerance left
    assert [getattr(f.scene.room.materials, g).reflectance for g in f.groups] == pytest.approx(f.rho)


@pytest.mark.slow
def test_noisy_walk_is_within_three_stderr_and_its_chi2_fits(backend, probe_dir):
    r = simulate_room_calibration(SC, 12, seed=3, snr_db=30, start_offset=-0.1, options=TINY)
    f = r.fit
    z = (f.rho - TRUTH) / f.stderr
    assert np.all(np.abs(z) < 3), (f.rho, f.stderr)
    assert np.all(f.stderr < 0.05) and f.p_value > 1e-3   # χ² of a correct model: not rejected
    assert np.allclose(np.diag(f.correlation), 1)


def test_too_few_and_degenerate_walks_are_one_line_errors():
    P = walk(SC, 3)
    with pytest.raises(InputError, match=r"^poses: 3 distinct known poses for 3 reflectances; .* at least 4"):
        simulate_room_calibration(SC, 3, options=TINY)
    one = np.tile([0.3, 0.2, 0.0, 0.0, 0.0, 0.0], (20, 1))
    one[:, 5] = np.linspace(0, 3, 20)                     # twenty yaws, one point
    with pytest.raises(InputError, match=r"^poses: all 20 poses are at one point \(0.3, 0.2, 0\) m") as e:
        fit_room(SC, one, np.zeros(20, int), np.zeros(20), np.zeros(20), options=TINY)
    assert "\n" not in str(e.value)
    with pytest.raises(InputError, match="no room"):
        fit_room(q.load_scene("aparicio2021"), P, np.zeros(3, int), np.zeros(3), np.zeros(3))
    with pytest.raises(InputError, match="groups"):
        fit_room(SC, P, np.zeros(3, int), np.zeros(3), np.zeros(3), groups=["windows"])


@pytest.mark.slow
def test_fisher_information_matches_the_fits_stderr(backend, probe_dir):
    # the CRLB at the truth is the noisy fit's covariance (the same walk, σ)
    r = simulate_room_calibration(SC, 12, seed=3, snr_db=30, start_offset=-0.1, options=TINY)
    L = len(SC.leds)
    P = walk(SC, 12, 3)
    sig = r.fit.sigma[1]
    F, J = fisher(SC, np.repeat(P, L, axis=0), np.tile(np.arange(L), 12), sig, options=TINY)
    crlb = np.sqrt(np.diag(np.linalg.inv(F)))
    assert J.shape == (48, 2, 3)
    assert crlb == pytest.approx(r.fit.stderr, rel=0.5)  # σ per row there, its median here


def test_cli_writes_the_fitted_room_and_the_estimator_uses_it(backend, probe_dir, tmp_path, capsys):
    out = tmp_path / "fitted.toml"
    assert main(["calibrate", "aparicio2021-room", "--room", "--simulate", "12", "--seed", "3", *TINY_FLAGS,
                 "--write-scene", str(out), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["written"] == str(out) and d["fit"]["groups"] == ["walls", "ceiling", "floor"]
    fitted = q.load_scene(out)
    rho = [getattr(fitted.room.materials, g).reflectance for g in ("walls", "ceiling", "floor")]
    assert rho == pytest.approx(d["fit"]["reflectance"]) and np.allclose(rho, TRUTH, atol=1e-3)
    P = walk(SC, 4, 7)
    resp = q.render(SC, P, "hybrid", **TINY)
    e = locate(SC, P, response=resp, room_model=room_model(SC, fitted, P, options=TINY)).only()
    assert e.ok.all() and np.nanmax(e.errors["position"]) < 1e-3
    capsys.readouterr()
    assert main(["calibrate", "aparicio2021-room", "--room", "--simulate", "2", *TINY_FLAGS]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "2 distinct known poses" in err
