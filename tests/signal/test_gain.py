"""Automatic front-end gain: the brightest record fills the stated fraction of the ADC, nothing on
the paper's grid clips, the choice does not depend on the batch, and the ADC's error on the pose
falls below a millimetre (the old fixed gain left ~1 cm)."""
import numpy as np
import pytest

import qadasim as q
from qadasim.errors import SceneError
from qadasim.pipeline import estimate
from qadasim.signal import measure
from qadasim.signal.codes import bipolar, kasami_set


@pytest.fixture(scope="module")
def scene():
    return q.load_scene("aparicio2021")


def v_sum_peak_per_gain(scene, pose) -> tuple[float, float]:
    """Largest |V_sum| and its in-band AC power per unit gain at ``pose``, built from scratch [V/(V/A)]."""
    s = scene.signal
    N, spc = 255 * 8, 8
    chips = bipolar(kasami_set(255)[[l.code for l in scene.leds]]).astype(float)
    b = (chips[:, :, None] * np.sin(2 * np.pi * (np.arange(spc) + 0.5) / spc)).reshape(len(scene.leds), N)
    B = np.fft.rfft(b, axis=-1)
    f = np.arange(B.shape[-1]) * s.sample_rate_hz / N
    B[:, ~((f > 0) & (f <= 2 * s.chip_rate_hz + 1e-6))] = 0
    cur = q.render(scene, [pose]).current_a[0].sum(-1)                 # (L,) [A]
    v = np.fft.irfft((s.modulation_depth * cur[:, None] * B).sum(0), n=N)
    return float(np.abs(v).max()), float(np.mean(v ** 2))


def test_brightest_record_fills_the_stated_fraction(scene):
    r = q.render(scene, q.Pose(0.3, -0.4, 0))
    fs2 = 0.5 * scene.signal.adc.full_scale_v
    # noise-free: the peak of V_sum at the brightest grid pose (the centre) is gain_fill of FS/2
    m = measure(r, scene, noise="none")
    assert m.gain.pose[:2] == (0.0, 0.0)
    pk, _ = v_sum_peak_per_gain(scene, q.Pose(0, 0, 0))
    assert abs(m.gain_v_per_a * pk / (scene.signal.gain_fill * fs2) - 1) < 1e-9
    # at 10 dB ('sum' reference) four noise standard deviations are kept free above the peak
    m10 = measure(r, scene, snr_db=10.0)
    pk, ps = v_sum_peak_per_gain(scene, q.Pose(0, 0, 0))
    top = m10.gain_v_per_a * (pk + 4 * np.sqrt(ps / 10.0))
    assert abs(top / (scene.signal.gain_fill * fs2) - 1) < 1e-6
    assert 1.2 < m.gain_v_per_a / m10.gain_v_per_a < 2.0
    # the difference stages bring V_lr, V_bt up to the converter as well
    assert 1.5 < m.settings.difference_gain < 3.0
    sc = scene.replace("signal.gain_fill", 0.4)
    assert abs(measure(r, sc, noise="none").gain_v_per_a / m.gain_v_per_a - 0.5) < 1e-9


@pytest.mark.slow
def test_no_clipping_on_the_paper_grid_at_any_studied_yaw(scene):
    g = scene.grid.points()[::3]
    poses = np.concatenate([np.c_[g, np.zeros((len(g), 2)), np.full(len(g), np.radians(a))]
                            for a in (0, 37, 120, 210, 240, 300)])
    r = q.render(scene, poses)
    for kw in ({"noise": "none"}, {"snr_db": 10.0}, {"noise": "physical"}):
        m = measure(r, scene, realizations=4, seed=1, **kw)
        assert not m.clipped.any(), kw
        assert m.adc_utilisation.max() <= scene.signal.gain_fill * (1 + 1e-9), kw


def test_gain_is_a_property_of_the_scene_not_the_batch(scene):
    r = q.render(scene, [q.Pose(0.9, 0.9, 0), q.Pose(-0.2, 0.1, 0, 0, 0, 1.0)])
    a = measure(r, scene, noise="physical")
    b = measure(r.subset([1]), scene, noise="physical")
    assert a.gain_v_per_a == b.gain_v_per_a and a.settings.difference_gain == b.settings.difference_gain
    # the ADC switch does not move the gain (it isolates the quantization)
    c = measure(r, scene.replace("signal.adc.enabled", False), noise="physical")
    assert c.gain_v_per_a == a.gain_v_per_a and not c.quantized and a.quantized


def test_adc_error_on_the_pose_is_below_a_millimetre(scene):
    """Noise-free, exact inverse, LM, Table 1 points × 3 yaws: the ADC's shift of the pose against
    the same chain with an ideal converter (exact to < 1 µm where it solves)."""
    pts = [(0, 0), (0, 0.5), (0, 1), (0.5, 0), (0.5, 0.5), (0.5, 1), (1, 0), (1, 0.5), (1, 1)]
    poses = np.array([[x, y, 0, 0, 0, np.radians(gm)] for x, y in pts for gm in (0, 120, 240)])
    kw = dict(algorithm="lm", inverse="exact", realizations=1, noise="none")
    ideal = estimate(scene.replace("signal.adc.enabled", False), poses, **kw)
    good = ideal.ok[:, 0] & (ideal.errors["position"][:, 0] < 1e-6)
    assert good.sum() >= 20

    def shift(sc):
        e = estimate(sc, poses, **kw)
        return np.linalg.norm(e.poses[good, 0, :3] - ideal.poses[good, 0, :3], axis=-1)

    auto = shift(scene)
    assert np.percentile(auto, 90) < 1e-3 and np.median(auto) < 0.7e-3
    fixed = shift(scene.replace("signal.gain", "fixed"))                # the old default, R_f = 1e6 V/A
    assert np.median(fixed) > 5 * np.median(auto)


def test_fixed_gain_keys_need_gain_fixed(scene):
    with pytest.raises(SceneError, match="gain_v_per_a.*gain = 'fixed'"):
        scene.replace("signal.gain_v_per_a", 1e7)
    with pytest.raises(SceneError, match="difference_gain"):
        scene.replace("signal.difference_gain", 2.0)
    sc = scene.replace({"signal.gain": "fixed", "signal.gain_v_per_a": 2e6, "signal.difference_gain": 2.0})
    m = measure(q.render(sc, q.Pose(0, 0, 0)), sc, noise="none")
    assert m.gain is None and m.gain_v_per_a == 2e6 and m.front_end_json()["gain"] == "fixed"
