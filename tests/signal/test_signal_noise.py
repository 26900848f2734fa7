"""Noise: the SNR definition measured on generated signals, the ratio spread against a closed form
derived here, physical noise PSDs against their textbook values, and the channel-mode choice."""
import numpy as np
import pytest

import qadasim as q
from qadasim.signal import measure, predict_ratio_std, trace
from qadasim.signal.codes import bipolar, kasami_set
from qadasim.signal.noise import K_B, Q_E



POSES = [q.Pose(0.5, 0.5, 0), q.Pose(-0.9, 0.2, 0, 0, 0, 2.0), q.Pose(1.0, -1.0, 0)]


@pytest.fixture(scope="module")
def scene():
    return q.load_scene("aparicio2021")


@pytest.fixture(scope="module")
def resp(scene):
    return q.render(scene, POSES)


def closed_form_std(scene, resp, snr_db):
    """σ(p_x), σ(p_y) per pose and LED for BPSK Kasami-255 at 8 samples/chip, built from scratch:
    σ_p = σ_n √(1 + p²) / s with s = A_k ‖P b_k‖², σ_n² = σ² ‖P b_k‖² N / (2 K) (white noise of
    variance σ² on K pass-band bins), σ² = P_s / SNR."""
    s = scene.signal
    N, spc = 255 * 8, 8
    chips = bipolar(kasami_set(255)[[l.code for l in scene.leds]]).astype(float)
    b = (chips[:, :, None] * np.sin(2 * np.pi * (np.arange(spc) + 0.5) / spc)).reshape(4, N)
    B = np.fft.rfft(b, axis=-1)
    f = np.arange(B.shape[-1]) * s.sample_rate_hz / N
    band = (f > 0) & (f <= 2 * s.chip_rate_hz + 1e-6)
    K = band.sum()
    Pb2 = 2.0 / N * (np.abs(B[:, band]) ** 2).sum(-1)                     # ‖P b_k‖²
    A = s.gain_v_per_a * s.modulation_depth * resp.current_a.sum(-1)      # (P, L) V_sum amplitudes [V]
    X = np.einsum("pl,lk->pk", A, B[:, band])
    Ps = 2.0 / N ** 2 * (np.abs(X) ** 2).sum(-1)                          # in-band AC power of V_sum
    sig2 = Ps / 10 ** (snr_db / 10)
    sn = np.sqrt(sig2[:, None] * Pb2[None] * N / (2 * K))
    px, py = resp.ratios()
    sk = A * Pb2[None]
    return sn * np.sqrt(1 + px ** 2) / sk, sn * np.sqrt(1 + py ** 2) / sk


@pytest.mark.slow
def test_snr_measured_on_generated_signals(scene, resp):
    """SNR = in-band AC power of noise-free V_sum / noise power in V_sum: measured from the records."""
    sc = scene.replace({"signal.adc.enabled": False})
    for p in range(len(POSES)):
        ps, pn, plr, pbt, cov = [], [], [], [], []
        for j in range(0, 64, 2):
            tr = trace(resp, sc, pose=p, realization=j, seed=11, snr_db=10.0)
            noise = tr.record_v - tr.clean_v
            ps.append(np.mean(tr.clean_v[0] ** 2))
            pn.append(np.mean(noise[0] ** 2))
            plr.append(np.mean(noise[1] ** 2))
            pbt.append(np.mean(noise[2] ** 2))
            cov.append(np.mean(noise[0] * noise[1]))
        snr = 10 * np.log10(np.mean(ps) / np.mean(pn))
        assert abs(snr - 10.0) < 0.1, snr
        # V_lr and V_bt carry independent noise of the same power (four equal quadrant noises)
        assert abs(10 * np.log10(np.mean(plr) / np.mean(pn))) < 0.15
        assert abs(10 * np.log10(np.mean(pbt) / np.mean(pn))) < 0.15
        assert abs(np.mean(cov)) < 0.03 * np.mean(pn)
    m = measure(resp, scene, realizations=200, seed=2)
    assert np.all(np.abs(m.snr_db_measured.mean(1) - 10.0) < 0.1)


def test_ratio_std_at_10db_matches_closed_form(scene, resp):
    m = measure(resp, scene, realizations=3000, seed=5)
    assert m.detected.mean() > 0.999
    sx, sy = closed_form_std(scene, resp, 10.0)
    mx, my = np.nanstd(m.px, axis=1), np.nanstd(m.py, axis=1)
    assert np.all(np.abs(mx / sx - 1) < 0.10), mx / sx
    assert np.all(np.abs(my / sy - 1) < 0.10), my / sy
    # the library's own propagation (with decorrelator and quantization) agrees with the closed form
    px, py = predict_ratio_std(resp, scene)
    assert np.all(np.abs(px / sx - 1) < 0.03) and np.all(np.abs(py / sy - 1) < 0.03)
    # and the estimate is unbiased to first order
    px0, _ = resp.ratios()
    assert np.all(np.abs(np.nanmean(m.px, 1) - px0) < 4 * sx / np.sqrt(3000))


def test_physical_noise_psd(scene):
    """Shot + thermal noise only: V_sum noise power = Σ_j R_f² (2 q I_j + 4kT/R_f) B, and
    Cov(V_sum, V_lr) = Σ_j H_sum,j H_lr,j S_j B (non-zero when the quadrant currents differ)."""
    # a large R_f makes shot noise (∝ each quadrant's own current) dominate the thermal noise
    sc = scene.replace({"signal.adc.enabled": False, "signal.dark_current_a": 2e-9, "signal.gain": "fixed", "signal.gain_v_per_a": 1e8, "signal.noise.amp_current_noise_a_rthz": 0.0, "signal.noise.amp_voltage_noise_v_rthz": 0.0, "signal.noise.ambient_w_m2": 1e-3})
    r = q.render(sc, q.Pose(0.8, 0.4, 0))
    s = sc.signal
    Rf = s.gain_v_per_a
    amb = 0.6 * 1e-3 * (2.75e-3) ** 2 / 4
    I = r.current_a[0].sum(0) + amb + 2e-9                            # (4,) mean quadrant currents [A]
    S = Rf ** 2 * (2 * Q_E * I + 4 * K_B * s.noise.temperature_k / Rf)  # [V²/Hz]
    N = 2040
    df = s.sample_rate_hz / N
    B = 510 * df                                                         # bins 1 … 510
    Hs, Hlr = np.array([1, 1, 1, 1]), np.array([1, -1, -1, 1])
    pn, c01 = [], []
    for j in range(48):
        tr = trace(r, sc, realization=j, seed=1, noise="physical")
        nz = tr.record_v - tr.clean_v
        pn.append(np.mean(nz[0] ** 2))
        c01.append(np.mean(nz[0] * nz[1]))
    assert abs(np.mean(pn) / ((Hs ** 2 * S).sum() * B) - 1) < 0.03
    exp_cov = (Hs * Hlr * S).sum() * B
    assert abs(exp_cov) > 0.2 * (Hs ** 2 * S).sum() * B             # the test is sensitive
    assert abs(np.mean(c01) - exp_cov) < 0.05 * (Hs ** 2 * S).sum() * B


def test_physical_ratio_std_matches_prediction(scene, resp):
    sc = scene.replace({"signal.adc.enabled": False, "signal.noise.ambient_w_m2": 20.0})
    m = measure(resp, sc, realizations=1500, seed=9, noise="physical")
    px, py = predict_ratio_std(resp, sc, noise="physical")
    assert np.all(np.abs(np.nanstd(m.px, 1) / px - 1) < 0.10)
    assert np.all(np.abs(np.nanstd(m.py, 1) / py - 1) < 0.10)


def test_voltage_noise_gain_with_capacitance(scene):
    """e_n alone with C_d: output PSD e_n² (1 + (2π f R_f C)²), integrated over the band."""
    from qadasim.signal.noise import quadrant_noise_psd

    # the feedback resistor's Johnson noise is taken out by difference (a temperature near 0 K is
    # refused at load: the plausible range starts at 1 K)
    sc = scene.replace({"signal.noise.amp_voltage_noise_v_rthz": 1e-8, "signal.noise.diode_capacitance_pf": 20.0, "signal.noise.amp_current_noise_a_rthz": 0.0})
    f = np.array([0.0, 1e3, 25e3])
    S = quadrant_noise_psd(sc.signal, np.zeros((1, 4)), f)[0, 0]
    S0 = quadrant_noise_psd(sc.replace("signal.noise.amp_voltage_noise_v_rthz", 0.0).signal, np.zeros((1, 4)), f)[0, 0]
    w = 2 * np.pi * f * 1e6 * 20e-12
    assert np.allclose(S - S0, 1e-16 * (1 + w ** 2), rtol=1e-6)


def test_channel_mode_choice(scene):
    r = q.render(scene, [q.Pose(0.4, -0.3, 0), q.Pose(-0.6, 0.8, 0)])
    px0, py0 = r.ratios()
    P, L, Q = r.power_w.shape
    T = 64
    bin_s = 1e-9
    # all power in one bin: a pure (common) delay → DC is enough; forced CIR reproduces the ratios
    cir = np.zeros((P, L, Q, T))
    cir[..., 3] = r.power_w
    r.cir_w, r.cir_bin_s = cir, bin_s
    sc = scene.replace({"signal.adc.enabled": False})
    m = measure(r, sc, noise="none")
    assert m.channel_mode == "dc" and m.delay_spread_s < 1e-15
    m = measure(r, sc.replace({"signal.channel": "cir"}), noise="none")
    assert m.channel_mode == "cir"
    assert np.nanmax(np.abs(m.px[:, 0] - px0)) < 1e-6 and np.nanmax(np.abs(m.py[:, 0] - py0)) < 1e-6
    # a long reflected tail, 2 µs behind, in every quadrant alike: spread ≫ 1e-3 chip → CIR
    cir2 = cir.copy()
    cir2[..., 3] *= 0.6
    r.cir_w = np.concatenate([cir2, np.zeros((P, L, Q, 2000))], -1)
    r.cir_w[..., 2003] = 0.4 * r.power_w
    m = measure(r, sc, noise="none")
    assert m.channel_mode == "cir" and m.delay_spread_s > 1e-3 / sc.signal.chip_rate_hz
    # identical delay profile in all quadrants of an LED: the ratios are unchanged to first order
    assert np.nanmax(np.abs(m.px[:, 0] - px0)) < 2e-3
    r.cir_w = None
