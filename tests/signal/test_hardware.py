"""The receiver as built (``signal.hardware``): checked against the ideal chain (an independent
implementation of the same physics), exact laws of the line model, first-principles DC levels,
and the issue's acceptance measurements at small sample counts."""
import numpy as np
import pytest

from qadasim import pipeline
from qadasim.config import bundled, load_scene
from qadasim.config.hardware import Hardware, PROFILES, SOURCES
from qadasim.engines import render
from qadasim.signal import measure
from qadasim.signal.asbuilt import measure_as_built
from qadasim.signal.electronics import draw_unit, tia_dc_v
from qadasim.signal.frontend import combination_matrix
from qadasim.signal.gain import auto_gain, prepare
from qadasim.signal.records import clean_records, resolve_settings
from qadasim.signal.synth import Draws, records

POSES = np.array([[0.3, 0.2, 0, 0, 0, 0.3], [-0.5, 0.4, 0, 0.05, -0.02, 1.0], [0.8, -0.7, 0, 0, 0, 2.0]])


@pytest.fixture(scope="module")
def paper():
    sc = load_scene("aparicio2021")
    return sc, render(sc, POSES)


def _random_poses(n, seed=1):
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(-1, 1, (n, 2)), np.zeros(n), np.zeros((n, 2)), rng.uniform(0, 2 * np.pi, n)]


def test_ideal_profile_is_the_default_and_changes_nothing(paper):
    sc, resp = paper
    assert Hardware().ideal and sc.signal.hardware.ideal
    explicit = sc.replace("signal.hardware", {"profile": "ideal"})
    a, b = measure(resp, sc, realizations=3, seed=2), measure(resp, explicit, realizations=3, seed=2)
    for k in ("px", "py", "psr", "lag", "amplitude", "snr_db_measured"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    assert a.saturated is None


@pytest.mark.parametrize("noise", ["none", "snr", "physical"])
def test_as_built_path_reproduces_the_ideal_chain(paper, noise):
    """Two implementations: the ideal chain's noise-free/noise split in float32, and the as-built
    path's whole records from the line model through the raw-record receiver, on the same noise."""
    sc, resp = paper
    sc = sc.replace("signal.noise.ambient_w_m2", 0.5)
    m = measure(resp, sc, realizations=4, seed=3, noise=noise)
    s, plan, mode, _, _ = prepare(resp, sc, None, noise)
    o = measure_as_built(plan, resp, sc, mode, 4, 3, np.arange(len(POSES)))
    tol = 1e-8 if noise == "none" else 2e-5          # float32 correlations of the ideal chain
    np.testing.assert_allclose(o["px"], m.px, atol=tol)
    np.testing.assert_allclose(o["py"], m.py, atol=tol)
    np.testing.assert_array_equal(o["lag"], m.lag)
    np.testing.assert_allclose(o["snr_db"], m.snr_db_measured, atol=1e-9)


def _rec(s, plan, cur, tau, eps, n=None):
    d = Draws(tau=np.atleast_2d(tau), eps=np.atleast_2d(eps), phase=np.zeros((1, 0)))
    return records(s, draw_unit(s, 4), plan.wave_spec, cur, 0.0, [], d, combination_matrix(4), plan.band,
                   plan.n_period, n or plan.n_period)[0]


def test_line_model_laws(paper):
    """A whole-sample start offset is a circular shift; the chirp-z path (ε ≠ 0) meets the FFT path
    as ε → 0; the sum channel is the sum of the quadrant rows' band-passed parts (no band-pass
    here means the full line set: compare with the band-pass off)."""
    sc, resp = paper
    s, plan, *_ = prepare(resp, sc, None, "none")
    cur = resp.current_a[0]
    L = cur.shape[0]
    a = _rec(s, plan, cur, np.zeros(L), np.zeros(L))
    b = _rec(s, plan, cur, np.full(L, 5.0), np.zeros(L))
    np.testing.assert_allclose(np.roll(a, 5, axis=-1), b, atol=1e-12 * np.abs(a).max())
    c = _rec(s, plan, cur, np.full(L, 5.0), np.full(L, 1e-13))
    np.testing.assert_allclose(c, b, atol=1e-9 * np.abs(a).max())
    s_off = s.model_copy(update={"bandpass": False})
    r = _rec(s_off, plan, cur, np.zeros(L), np.zeros(L))
    np.testing.assert_allclose(r[4], r[:4].sum(0), atol=1e-12 * np.abs(r).max())


def test_tia_dc_level_from_first_principles(paper):
    """V_DC = R_f (Ī_LED + R_λ E A_open / 4 + I_dark) per quadrant (DESIGN.md §8), DC-coupled;
    0 with DC restoration."""
    sc, resp = paper
    E = 10.0
    sc = sc.replace("signal.noise.ambient_w_m2", E).replace("signal.gain", "fixed").replace("signal.gain_v_per_a", 1e6)
    s = resolve_settings(sc)
    amb = sc.receiver.diode.responsivity_a_per_w * E * sc.receiver.aperture.open_area / 4
    led = resp.current_a[0].sum(0)          # the codes are balanced to within one chip in 255
    want = 1e6 * (led + amb + s.dark_current_a)
    _, plan, mode, _, _ = prepare(resp, sc, None, "none")
    got = tia_dc_v(s, None, clean_records(plan, resp, sc, np.array([0]), mode).dc_current[0])
    np.testing.assert_allclose(got, want, rtol=2e-2)
    assert amb == pytest.approx(0.6 * 10 * 2.75e-3 ** 2 / 4, rel=0.05)       # ≈ 11 µA at 10 W/m²
    ac = s.model_copy(update={"hardware": Hardware(front_end={"coupling": "ac"})})
    assert not tia_dc_v(ac, None, np.array([1e-6])).any()


def test_saturation_at_10_w_m2_and_ac_coupling_restores(paper):
    """The prototype's DC-coupled TIA, its gain sized in the dark, under 10 W/m²: every LED of every
    record saturated, no pose ok; with DC restoration the same scene gives poses."""
    sc, _ = paper
    dark = sc.replace("signal.hardware", {"profile": "aparicio2021"})
    g = auto_gain(dark, resolve_settings(dark)).gain_v_per_a
    bright = (dark.replace("signal.noise.ambient_w_m2", 10.0).replace("signal.noise.mode", "physical")
              .replace("signal.gain", "fixed").replace("signal.gain_v_per_a", g))
    est = pipeline.estimate(bright, POSES, realizations=2, seed=1, algorithm="ippe")
    m = est.measurement
    assert m.saturated.all() and (m.reason_code == 4).all() and not est.only().ok.any()
    assert m.saturated_parts[..., :4].all()                                   # every TIA railed
    assert all("saturated" in r for r in est.only().reason.ravel())
    ac = pipeline.estimate(bright.replace("signal.hardware.front_end.coupling", "ac"), POSES, realizations=2, seed=1,
                           algorithm="ippe")
    assert ac.only().ok.all() and not ac.measurement.saturated.any()
    assert np.nanmedian(ac.only().errors["position"]) < 0.5
    # the automatic gain keeps DC headroom instead: smaller R_f, no saturation
    auto = bright.replace({"signal.gain": "auto", "signal.gain_v_per_a": 1e6})
    assert auto_gain(auto, resolve_settings(auto)).gain_v_per_a < g / 10
    assert not pipeline.estimate(auto, POSES, realizations=1, seed=1).measurement.saturated.any()


def _median(sc, poses, R=6, snr=30.0):
    e = pipeline.estimate(sc, poses, realizations=R, seed=1, snr_db=snr, algorithm="ippe").only()
    assert e.ok.mean() > 0.9
    return float(np.nanmedian(e.errors["position"]))


@pytest.mark.slow
def test_fractional_receiver_recovers_arbitrary_code_phases_and_clocks(paper):
    """Random fractional start offsets and ±100 ppm clocks at 30 dB: the fractional receiver's median
    within 1.3× of the synchronous case; the whole-sample receiver is far off."""
    sc, _ = paper
    poses = _random_poses(8)
    sync = _median(sc, poses)
    timing = {"offsets": "random", "clock_ppm": 100.0}
    frac = _median(sc.replace("signal.hardware", {"timing": timing, "receiver": {"acquisition": "fractional"}}), poses)
    grid = _median(sc.replace("signal.hardware", {"timing": timing}), poses)
    assert frac <= 1.3 * sync
    assert grid > 1.5 * sync


@pytest.mark.slow
def test_flicker_rejected_by_the_default_pass_band(paper):
    """10 % flicker at 100 Hz on 1 W/m² (physical noise): the default (rejecting) pass band within
    1.3× of no flicker; the unrejected band worse."""
    sc, _ = paper
    sc = sc.replace("signal.noise.ambient_w_m2", 1.0).replace("signal.noise.mode", "physical")
    poses = _random_poses(8)
    fl = {"flicker_depth": 0.1, "flicker_hz": 100.0}
    base = _median(sc, poses, snr=None)
    auto = _median(sc.replace("signal.hardware", {"interference": fl}), poses, snr=None)
    none = _median(sc.replace("signal.hardware", {"interference": fl, "receiver": {"reject": "none"}}), poses, snr=None)
    assert auto <= 1.3 * base
    assert none > 1.5 * base


def test_quadrant_gain_mismatch_follows_the_combination(paper):
    """Noise-free, ADC off: with drawn quadrant gains (1 + δ_j) the ratios are the combination of the
    weighted currents, p_x = Σ_j H_lr,j (1 + δ_j) I_j / Σ_j (1 + δ_j) I_j (an independent formula)."""
    sc, resp = paper
    sc = (sc.replace("signal.hardware", {"tolerances": {"quadrant_gain": 0.05, "unit": 7}})
          .replace("signal.adc.enabled", False))
    m = measure(resp, sc, noise="none")
    s = resolve_settings(sc)
    w = resp.current_a * (1 + draw_unit(s, 4).gain)[None, None, :]
    H = combination_matrix(4)
    want = np.einsum("j,plj->pl", H[1], w) / w.sum(-1)
    np.testing.assert_allclose(m.px[:, 0], want, atol=1e-9)
    assert np.abs(m.px[:, 0] - resp.ratios()[0]).max() > 1e-3             # the mismatch is visible


def test_profile_values_have_sources():
    flat = []

    def walk(d, pre=""):
        for k, v in d.items():
            (walk(v, pre + k + ".") if isinstance(v, dict) else flat.append(pre + k))
    walk(PROFILES["aparicio2021"])
    assert set(flat) <= set(SOURCES), set(flat) - set(SOURCES)
    hw = Hardware(profile="aparicio2021", tolerances={"quadrant_gain": 0.02})
    assert hw.tolerances.quadrant_gain == 0.02 and hw.front_end.rail_v == 1.55 and not hw.ideal


@pytest.mark.parametrize("table, key", [
    ("tolerances = { quadrant_gain = 0.9 }", "quadrant_gain"),
    ("timing = { clock_ppm = -5.0 }", "clock_ppm"),
    ("timing = { clock_ppm = 1e6 }", "clock_ppm"),
    ('profile = "lab"', "profile"),
    ("front_end = { rail_v = 0.0 }", "rail_v"),
    ("interference = { flicker_depth = 2.0 }", "flicker_depth"),
    ("converter = { channel_delay_s = [0.0, 1.0, 0.0] }", "channel_delay_s"),
    ("wiring = 1", "wiring"),
    ("timing = { offset_chips = [0.5] }", "offset_chips"),          # one offset for four LEDs
])
def test_bad_hardware_is_one_line_naming_the_key(table, key, tmp_path, capsys):
    from qadasim.cli import main
    src = tmp_path / "s.toml"
    src.write_text((bundled("scenes") / "aparicio2021.toml").read_text() + f"\n[signal.hardware]\n{table}\n")
    try:
        code = main(["scene", str(src)])
    except SystemExit as e:
        code = e.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and key in err[0], err


def test_as_built_path_with_a_delay_profile_reproduces_the_ideal_cir_chain(paper):
    """The CIR channel (direct light plus a reflection 2 µs later, 40 % of the power, different per
    quadrant) through both implementations, noise-free."""
    import dataclasses
    sc, resp = paper
    sc = sc.replace({"signal.channel": "cir", "signal.adc.enabled": False})
    T, bin_s = 64, 5e-8
    cir = np.zeros(resp.power_w.shape + (T,))
    cir[..., 0] = resp.power_w
    cir[..., 40] = 0.4 * resp.power_w[..., ::-1]
    r_l = sc.receiver.diode.responsivity_a_per_w
    r = dataclasses.replace(resp, cir_w=cir, cir_bin_s=bin_s, power_w=cir.sum(-1), current_a=r_l * cir.sum(-1))
    m = measure(r, sc, noise="none")
    assert m.channel_mode == "cir"
    s, plan, mode, _, _ = prepare(r, sc, None, "none")
    o = measure_as_built(plan, r, sc, mode, 1, 0, np.arange(len(POSES)))
    np.testing.assert_allclose(o["px"], m.px, atol=1e-9)
    np.testing.assert_allclose(o["py"], m.py, atol=1e-9)


@pytest.mark.slow
def test_flat_field_recovers_the_drawn_gains_and_removes_them(paper):
    """Noise-free: the fitted gains equal the drawn receiver's (relative to their mean) to 1e-4;
    corrected ratios come ≥ 10× closer to the rendered truth; at 30 dB the pose error after the
    flat field is within 1.3× of matched quadrants (issue 20's acceptance)."""
    from qadasim.analysis.calibration import simulate_flat_field
    sc, resp = paper
    mis = sc.replace("signal.hardware", {"tolerances": {"quadrant_gain": 0.01, "unit": 3},
                                         }).replace("signal.adc.enabled", False)
    ff = simulate_flat_field(mis, 12, seed=2)
    np.testing.assert_allclose(ff.fit.gains, ff.truth, atol=1e-4)
    cal = mis.replace("signal.hardware.receiver.quadrant_gains", list(ff.fit.gains))
    truth = np.stack(resp.ratios(), -1)
    before = np.stack([measure(resp, mis, noise="none").px[:, 0], measure(resp, mis, noise="none").py[:, 0]], -1)
    m = measure(resp, cal, noise="none")
    after = np.stack([m.px[:, 0], m.py[:, 0]], -1)
    assert np.abs(after - truth).max() * 10 < np.abs(before - truth).max()
    poses = _random_poses(8, seed=5)
    adc = lambda s: s.replace("signal.adc.enabled", True)
    matched, calibrated = _median(adc(sc), poses), _median(adc(cal), poses)
    assert calibrated <= 1.3 * matched


def test_calibrate_flat_field_command(capsys):
    from qadasim.cli import main
    sc = "aparicio2021"
    code = main(["calibrate", sc, "--simulate", "6", "--flat-field", "--json"])
    import json
    d = json.loads(capsys.readouterr().out)
    assert code in (0, None) and len(d["fit"]["quadrant_gains"]) == 4
    np.testing.assert_allclose(d["fit"]["quadrant_gains"], 1.0, atol=1e-4)     # matched: 1 (12-bit ADC: 1e-5)


def test_electronics_budget_rows(paper):
    """The budget's ideal row is the ideal chain's own median (the same poses through
    pipeline.estimate directly); a 5 % quadrant-gain tolerance costs more than none."""
    from qadasim.analysis.validate.electronics import electronics_budget
    sc, _ = paper
    rows = (("ideal", False, {}), ("5 % gains", False, {"tolerances": {"quadrant_gain": 0.05}}))
    b = electronics_budget(sc, n_poses=4, realizations=2, seed=3, snr_db=30.0, rows=rows)
    e = pipeline.estimate(sc, b.poses, engine="analytic", realizations=2, seed=3, snr_db=30.0, algorithm="ippe").only()
    assert b.rows[0].median_m == pytest.approx(float(np.nanmedian(e.errors["position"])), rel=1e-12)
    assert b.rows[1].median_m > b.rows[0].median_m
    j = b.to_json()
    assert j["available"] and len(j["rows"]) == 2 and "poses" not in j


def test_receiver_model_meets_the_synthesised_records(paper):
    """Two evaluations of a clock-offset line sum: the receiver's power series in ε (inverse FFTs)
    against the synthesiser's chirp z transform, for ε up to 7e-4 and offsets up to most of a period."""
    import scipy.fft as sfft
    from qadasim.signal.electronics import band_mask
    from qadasim.signal.receiver import receiver_model
    sc, resp = paper
    s, plan, *_ = prepare(resp, sc, None, "none")
    n = plan.n_period
    mask = band_mask(s, plan.band, n, n)
    model = receiver_model(s, plan.wave_spec, n, n, plan.band)
    cur = np.zeros_like(resp.current_a[0])
    cur[1] = resp.current_a[0][1]
    for eps, tau in ((1e-4, 3.3), (-7e-4, 1500.2), (1e-9, 0.7)):
        rec = _rec(s, plan, cur, np.array([0, tau, 0, 0.0]), np.array([0, eps, 0, 0.0]))[4]
        X = sfft.rfft(rec)[mask]
        w = model.waves(np.array([1]), np.array([tau]), np.array([eps]), False)[0][:, 0]
        a = (np.vdot(w, X) / np.vdot(w, w)).real
        assert np.abs(a * w - X).max() < 1e-10 * np.abs(X).max()


def test_burst_emission_gates_each_code(paper):
    """One-shot emission: a start offset of k whole samples leaves the continuous record shifted by k
    with its first k samples at the LED's mean (zero modulation), and k = 0 is the continuous record."""
    sc, resp = paper
    s, plan, *_ = prepare(resp, sc, None, "none")
    sb = s.model_copy(update={"hardware": Hardware(timing={"emission": "burst"})})
    cur = np.zeros_like(resp.current_a[0])
    cur[2] = resp.current_a[0][2]
    L = cur.shape[0]
    k = 37
    cont = _rec(s, plan, cur, np.zeros(L), np.zeros(L))
    np.testing.assert_array_equal(_rec(sb, plan, cur, np.zeros(L), np.zeros(L)), cont)
    b = _rec(sb, plan, cur, np.full(L, float(k)), np.zeros(L))
    want = np.roll(cont, k, axis=-1)
    want[:, :k] = 0.0
    np.testing.assert_allclose(b, want, atol=1e-12 * np.abs(cont).max())


def test_a_study_counts_saturated_leds(tmp_path):
    """The study table's n_saturated: the prototype's DC-coupled front end with its dark-sized gain
    under 10 W/m² loses every LED of every row to its rails; the ideal receiver none."""
    import pyarrow.parquet as pq
    from qadasim.config.dump import scene_toml
    from qadasim.study import run_study
    sc = load_scene("aparicio2021").replace("signal.hardware", {"profile": "aparicio2021"})
    g = auto_gain(sc, resolve_settings(sc)).gain_v_per_a
    bright = sc.replace({"signal.noise.ambient_w_m2": 10.0, "signal.noise.mode": "physical", "signal.gain": "fixed",
                         "signal.gain_v_per_a": g})
    (tmp_path / "s.toml").write_text(scene_toml(bright))
    for name, scene in (("bright", "s.toml"), ("ideal", "aparicio2021")):
        st = tmp_path / f"{name}.toml"
        st.write_text(f'name = "{name}"\nscene = "{scene}"\nrealizations = 2\nalgorithms = ["ippe"]\n'
                      '[poses]\npoints_m = [[0.3, 0.2, 0.0], [-0.4, 0.1, 0.0]]\n[noise]\nmode = "physical"\n')
        t = pq.read_table(run_study(st, tmp_path / name)).to_pydict()
        n = np.array(t["n_saturated"])
        assert (n == (4 if name == "bright" else 0)).all(), (name, n)
        assert (not any(t["ok"])) if name == "bright" else all(t["ok"])


def test_room_calibration_start_offset_out_of_range_is_one_line(capsys):
    from qadasim.cli import main
    try:
        code = main(["calibrate", "aparicio2021-room", "--room", "--simulate", "20", "--start-offset", "5"])
    except SystemExit as e:
        code = e.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--start-offset" in err[0], err
