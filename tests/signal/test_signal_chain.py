"""Signal chain end to end: signs, noise-free exactness, MAI, detection, ADC, seeding, trace."""
import numpy as np
import pytest

import qadasim as q
from qadasim.config import Photodiode
from qadasim.channel import ChannelResponse
from qadasim.signal import REASONS, measure, trace
from qadasim.signal.waveforms import led_intensity, modulation_waveforms



@pytest.fixture(scope="module")
def scene():
    return q.load_scene("aparicio2021")


@pytest.fixture(scope="module")
def grid_response(scene):
    g = np.round(np.arange(-1.0, 1.0001, 0.1), 10)
    poses = [q.Pose(x, y, 0.0, 0.0, 0.0, gam) for x in g for y in g for gam in (0.0, 2.1)]
    return q.render(scene, poses)


def synthetic(power):
    """A response with given (P, L, 4) powers [W], all LEDs 'ok'."""
    power = np.asarray(power, float)
    P, L = power.shape[:2]
    return ChannelResponse(poses=np.zeros((P, 6)), led_ids=[f"L{k + 1}" for k in range(L)], power_w=power,
                           current_a=0.6 * power, status=np.zeros((P, L), np.int8), direct_w=power.copy())


def test_intensity_nonnegative_and_bpsk_mean_power():
    chips = np.where(np.random.default_rng(0).random((3, 255)) < 0.5, 1, -1)
    for mod in ("bpsk", "baseband"):
        b = modulation_waveforms(chips, 8, mod, 1)
        I = led_intensity(np.array([0.5, 1.0, 2.0]), 1.0, b)
        assert I.min() >= 0.0
        assert np.abs(b).max() <= 1.0
    b = modulation_waveforms(chips, 8, "bpsk", 2)
    # an integer number of carrier cycles per chip: each chip has zero mean, the LED emits P̄ on average
    assert np.allclose(b.reshape(3, 255, 8).mean(-1), 0.0, atol=1e-12)


def test_quadrant_signs(scene):
    """LED k lights quadrant k only: Q1 (+x,+y) → (+1,+1), Q2 → (−1,+1), Q3 → (−1,−1), Q4 → (+1,−1)."""
    power = np.zeros((1, 4, 4))
    for k in range(4):
        power[0, k, k] = 3e-8
    sc = scene.replace({"signal.adc.enabled": False})
    m = measure(synthetic(power), sc, noise="none")
    assert np.allclose(m.px[0, 0], [1, -1, -1, 1], atol=1e-12)
    assert np.allclose(m.py[0, 0], [1, 1, -1, -1], atol=1e-12)


@pytest.mark.parametrize("variant", [
    {},                                                   # default BPSK, Kasami-255, 8 samples/chip
    {"modulation": "baseband"},
    {"cycles_per_chip": 2},
    {"bandpass": False},
    {"periods": 2},
    {"code": {"family": "gold", "length": 127}},
    {"code": {"family": "kasami", "length": 1023}, "samples_per_chip": 4},
])
def test_noise_free_ratios_equal_rendered(scene, grid_response, variant):
    """All 4 LEDs at once on 882 poses: the chain returns the rendered ratios (decorrelator)."""
    r = grid_response if not variant else grid_response.subset(slice(0, None, 7))
    sc = scene.replace({"signal.adc.enabled": False} | {f"signal.{k}": v for k, v in variant.items()})
    m = measure(r, sc, noise="none")
    px0, py0 = r.ratios()
    ok = r.status == 0
    assert ok.sum() > 0.9 * ok.size
    assert np.array_equal(m.detected[:, 0], ok)
    assert np.nanmax(np.abs(m.px[:, 0] - px0)[ok]) < 1e-6
    assert np.nanmax(np.abs(m.py[:, 0] - py0)[ok]) < 1e-6


@pytest.mark.slow
def test_very_high_snr_and_fine_adc(scene, grid_response):
    r = grid_response.subset(slice(0, None, 5))
    px0, py0 = r.ratios()
    ok = (r.status == 0)[:, None]
    for sc, kw in ((scene.replace({"signal.adc.enabled": False}), {"snr_db": 300}),
                   (scene.replace({"signal.adc.bits": 24}), {"noise": "none"}),
                   (scene.replace({"signal.adc.bits": 24}), {"snr_db": 300})):
        m = measure(r, sc, realizations=2, **kw)
        assert np.max(np.abs(np.where(ok, m.px - px0[:, None], 0))) < 1e-6
        assert np.max(np.abs(np.where(ok, m.py - py0[:, None], 0))) < 1e-6


def test_plain_matched_filter_has_mai_bias(scene, grid_response):
    """Measured, not assumed: without the decorrelator Kasami-255 MAI biases p by ≫ 1e-6."""
    r = grid_response.subset(slice(0, None, 11))
    sc = scene.replace({"signal.adc.enabled": False, "signal.mai_cancellation": False})
    m = measure(r, sc, noise="none")
    px0, _ = r.ratios()
    err = np.abs(m.px[:, 0] - px0)
    assert np.nanmax(err) > 1e-3


def test_paper_max_rule_loses_sign(scene):
    r = q.render(scene, q.Pose(0.5, 0.5, 0))
    sc = scene.replace({"signal.adc.enabled": False})
    m = measure(r, sc, noise="none", ratio_rule="paper-max")
    px0, _ = r.ratios()
    neg = px0[0] < 0
    assert neg.any()
    assert np.all(m.px[0, 0][neg] > 0)          # a negative correlation peak is never a max
    assert m.settings.ratio_rule == "paper-max"


def test_zero_power_led_is_undetected(scene):
    r = q.render(scene, q.Pose(0.3, -0.2, 0))
    power = r.power_w.copy()
    power[:, 2] = 0.0                           # LED 3 rendered "ok" but dark: only noise at its code
    m = measure(synthetic(power), scene, realizations=400, seed=3)
    assert (m.reason_code[0, :, 2] == 2).mean() > 0.99
    assert m.detected[0, :, [0, 1, 3]].mean() > 0.99
    assert np.all(np.isnan(m.px[0, :, 2][m.reason_code[0, :, 2] != 0]))


def test_not_rendered_led_reported(scene):
    # tilted far enough that some LED falls behind / outside the field of view
    r = q.render(scene, q.Pose(1.0, 1.0, 0.0, np.radians(70), 0.0, 0.0))
    assert (r.status != 0).any()
    m = measure(r, scene, realizations=20)
    bad = r.status[0] != 0
    assert np.all(m.reason_code[0][:, bad] == 1)
    assert np.all(np.isnan(m.px[0][:, bad]))
    assert not m.detected[0][:, bad].any()
    assert REASONS[1] == "not_rendered"


def test_adc_clipping_is_reported(scene):
    r = q.render(scene, q.Pose(0.0, 0.0, 0))
    sc = scene.replace({"signal.adc.full_scale_v": 0.1, "signal.gain": "fixed"})   # R_f = 1e6 V/A
    m = measure(r, sc, realizations=8)
    assert m.clipped.all() and m.adc_utilisation[0] > 1
    assert np.all(m.reason_code == 3) and np.all(np.isnan(m.px))
    # the automatic gain follows the converter: no clipping at its brightest pose (the centre)
    m2 = measure(r, scene.replace("signal.adc.full_scale_v", 0.1), realizations=8)
    assert not m2.clipped.any() and m2.gain is not None and m2.gain_v_per_a < 1e6


def test_seeding_independent_of_batch_threads_and_count(scene):
    poses = [q.Pose(x, 0.3, 0) for x in np.linspace(-0.8, 0.8, 6)]
    r = q.render(scene, poses)
    full = measure(r, scene, realizations=150, seed=7, workers=2)
    part = measure(r.subset(slice(3, 5)), scene, realizations=70, seed=7, pose_ids=[3, 4], workers=1)
    assert np.array_equal(full.px[3:5, :70], part.px, equal_nan=True)
    assert np.array_equal(full.psr[3:5, :70], part.psr)
    again = measure(r, scene, realizations=150, seed=7, workers=1)
    assert np.array_equal(full.px, again.px, equal_nan=True)
    other = measure(r, scene, realizations=10, seed=8)
    assert not np.allclose(other.px, full.px[:, :10], equal_nan=True)


def test_trace_is_the_same_realization(scene):
    r = q.render(scene, [q.Pose(0.1, 0.2, 0), q.Pose(-0.5, 0.7, 0, 0, 0, 1.0)])
    m = measure(r, scene, realizations=80, seed=4, pose_ids=[10, 11])
    tr = trace(r, scene, pose=1, realization=71, seed=4, pose_id=11)
    assert np.array_equal(tr.px, m.px[1, 71], equal_nan=True)
    assert np.array_equal(tr.lag, m.lag[1, 71])
    assert tr.record_v.shape == (3, 2040) and tr.corr.shape == (3, 4, 2040)
    # the correlations in the trace peak where the chain read them
    assert np.array_equal(np.argmax(tr.corr[0], axis=-1), tr.lag)


def test_photodiode_receiver_detects_without_ratios(scene):
    sc = scene.model_copy(update={"receiver": Photodiode()})
    sc = sc.replace({"signal.adc.enabled": False})
    r = q.render(sc, q.Pose(0.5, 0.5, 0))
    m = measure(r, sc, realizations=4)
    assert m.detected.all() and np.all(np.isnan(m.px))


def test_plot_acquisition(scene, tmp_path):
    from qadasim.plots.signal import plot_acquisition

    r = q.render(scene, q.Pose(0.5, 0.5, 0))
    fig = plot_acquisition(trace(r, scene, seed=1))
    out = tmp_path / "acq.png"
    fig.savefig(out, dpi=50)
    assert out.stat().st_size > 10_000
