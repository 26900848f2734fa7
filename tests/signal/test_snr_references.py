"""The SNR definitions (``signal.noise.snr_reference``): the generated signals measure the stated
SNR under each, with the signal powers built here from the rendered currents and the codes, and
the noise taken from the drawn records; the ratio spread follows the library's prediction."""
import numpy as np
import pytest

import qadasim as q
from qadasim.config import SignalSettings
from qadasim.signal import measure, predict_ratio_std, trace
from qadasim.signal.codes import bipolar, kasami_set

POSES = [q.Pose(0.5, 0.5, 0), q.Pose(-0.9, 0.2, 0, 0, 0, 2.0)]
H = np.array([[1, 1, 1, 1], [1, -1, -1, 1], [1, 1, -1, -1]], float)
SNR = 10.0


@pytest.fixture(scope="module")
def scene():
    return q.load_scene("aparicio2021").replace("signal.adc.enabled", False)


@pytest.fixture(scope="module")
def resp(scene):
    return q.render(scene, POSES)


def parts(scene, resp, pose, gain):
    """(L, Q, N) band-passed TIA output of each LED in each quadrant, built from scratch [V]: R_f κ I_kj
    times the BPSK Kasami-255 waveform at 8 samples/chip, restricted to (0, 2 R_c]."""
    s = scene.signal
    N, spc = 255 * 8, 8
    chips = bipolar(kasami_set(255)[[l.code for l in scene.leds]]).astype(float)
    b = (chips[:, :, None] * np.sin(2 * np.pi * (np.arange(spc) + 0.5) / spc)).reshape(len(scene.leds), N)
    B = np.fft.rfft(b, axis=-1)
    f = np.arange(B.shape[-1]) * s.sample_rate_hz / N
    B[:, ~((f > 0) & (f <= 2 * s.chip_rate_hz + 1e-6))] = 0
    w = np.fft.irfft(B, n=N, axis=-1)                                     # band-limited b_k = ref_k
    amp = gain * s.modulation_depth * resp.current_a[pose]                # (L, Q) [V]
    return amp[:, :, None] * w[:, None, :], w


def noise_records(resp, scene, pose, ref, n=40):
    recs = [trace(resp, scene, pose=pose, realization=j, seed=3, snr_db=SNR, snr_reference=ref) for j in range(n)]
    return np.stack([t.record_v - t.clean_v for t in recs]), recs[0]


@pytest.mark.parametrize("pose", [0, 1])
def test_sum_and_led_references(scene, resp, pose):
    for ref in ("sum", "led"):
        nz, tr = noise_records(resp, scene, pose, ref)
        part, _ = parts(scene, resp, pose, tr.settings.gain_v_per_a)
        v_sum = part.sum((0, 1))
        ps = np.mean(v_sum ** 2) if ref == "sum" else np.mean(np.mean(part.sum(1) ** 2, -1))
        pn = np.mean(nz[:, 0] ** 2)
        assert abs(10 * np.log10(ps / pn) - SNR) < 0.1, (ref, 10 * np.log10(ps / pn))
        for c in (1, 2):                        # V_lr, V_bt: independent noise of the same power
            assert abs(10 * np.log10(np.mean(nz[:, c] ** 2) / pn)) < 0.1
            assert abs(np.mean(nz[:, 0] * nz[:, c])) < 0.03 * pn
    # one LED carries about a quarter of the summed power: the 'led' noise is ~6 dB lower (per unit gain)
    pw = {}
    for ref in ("sum", "led"):
        nz, tr = noise_records(resp, scene, pose, ref, 16)
        pw[ref] = np.mean(nz[:, 0] ** 2) / tr.settings.gain_v_per_a ** 2
    assert 4.5 < 10 * np.log10(pw["sum"] / pw["led"]) < 7.5


@pytest.mark.parametrize("pose", [0, 1])
def test_measured_reference_is_awgn_per_signal(scene, resp, pose):
    """awgn(x, snr, 'measured'): each channel's own mean square over SNR, white over (0, f_s/2)."""
    nz, tr = noise_records(resp, scene, pose, "measured")
    part, _ = parts(scene, resp, pose, tr.settings.gain_v_per_a)
    clean = np.einsum("cj,ljn->cn", H, part)                             # V_sum, V_lr, V_bt
    for c in range(3):
        snr = 10 * np.log10(np.mean(clean[c] ** 2) / np.mean(nz[:, c] ** 2))
        assert abs(snr - SNR) < 0.1, (c, snr)
    # V_lr is a fraction of V_sum, so its noise is too; the channels' noises are independent
    assert np.mean(nz[:, 1] ** 2) < 0.5 * np.mean(nz[:, 0] ** 2)
    assert abs(np.mean(nz[:, 0] * nz[:, 1])) < 0.03 * np.sqrt(np.mean(nz[:, 0] ** 2) * np.mean(nz[:, 1] ** 2))
    # white over the whole sampled band: the pass band (0, 25 kHz] holds half of the noise
    spec = np.abs(np.fft.rfft(nz[:, 0], axis=-1)) ** 2
    f = np.arange(spec.shape[-1]) * scene.signal.sample_rate_hz / nz.shape[-1]
    inband = spec[:, (f > 0) & (f <= 25e3 + 1e-6)].sum() / spec.sum()
    assert abs(inband - 0.5) < 0.01


@pytest.mark.parametrize("pose", [0, 1])
def test_quadrant_reference_adds_noise_before_the_sums(scene, resp, pose):
    nz, tr = noise_records(resp, scene, pose, "quadrant")
    part, _ = parts(scene, resp, pose, tr.settings.gain_v_per_a)
    pq = np.mean(part.sum(0) ** 2, -1) / 10 ** (SNR / 10)                # (Q,) each quadrant's noise power
    cov = np.einsum("rcn,rdn->cd", nz, nz) / (nz.shape[0] * nz.shape[-1])
    expect = H @ np.diag(pq) @ H.T
    assert np.allclose(cov, expect, atol=0.03 * expect[0, 0]), (cov / expect[0, 0], expect / expect[0, 0])
    assert abs(expect[0, 1]) > 0.1 * expect[0, 0]                       # the test sees the correlation


@pytest.mark.parametrize("pose", [0, 1])
def test_matched_reference_is_the_filter_output_snr(scene, resp, pose):
    """SNR = mean over LEDs of (noise-free peak of LED k alone)² / variance of the filter's noise."""
    nz, tr = noise_records(resp, scene, pose, "matched")
    part, w = parts(scene, resp, pose, tr.settings.gain_v_per_a)
    led = part.sum(1)                                                    # (L, N) each LED in V_sum
    peak = np.einsum("kn,kn->k", led, w)                                 # LED k's own filter at lag 0
    # filter outputs of the noise at every lag: y_k[τ] = Σ_n z[n] w_k[n − τ]
    Z, W = np.fft.rfft(nz[:, 0], axis=-1), np.fft.rfft(w, axis=-1)
    y = np.fft.irfft(Z[:, None, :] * np.conj(W)[None], n=nz.shape[-1], axis=-1)
    snr = 10 * np.log10(np.mean(peak ** 2) / np.mean(y ** 2))
    assert abs(snr - SNR) < 0.15, snr
    # the filter's processing gain: the input SNR (sum definition) is ~25 dB lower
    pin = 10 * np.log10(np.mean(led.sum(0) ** 2) / np.mean(nz[:, 0] ** 2))
    assert -30 < pin - SNR < -20, pin


# 'matched' at 10 dB leaves the peak barely above the noise's own maxima (detection fails): 35 dB
@pytest.mark.parametrize("ref, snr", [("sum", SNR), ("measured", SNR), ("quadrant", SNR), ("led", SNR),
                                      ("matched", 35.0)])
def test_ratio_spread_follows_the_prediction(scene, resp, ref, snr):
    m = measure(resp, scene, realizations=800, seed=5, snr_db=snr, snr_reference=ref)
    px, py = predict_ratio_std(resp, scene, snr_db=snr, snr_reference=ref)
    ok = m.detected.mean(1) > 0.999
    assert ok.mean() > 0.7
    assert np.all(np.abs(np.nanstd(m.px, 1)[ok] / px[ok] - 1) < 0.12)
    assert np.all(np.abs(np.nanstd(m.py, 1)[ok] / py[ok] - 1) < 0.12)
    # snr_db_measured reports every reference in the 'sum' definition
    if ref == "sum":
        assert np.all(np.abs(m.snr_db_measured.mean(1) - SNR) < 0.1)


def test_unknown_reference_is_rejected():
    with pytest.raises(Exception, match="snr_reference"):
        SignalSettings.model_validate({"noise": {"snr_reference": "peak"}})
