"""First-order analytic spread of the ratios p_x, p_y at the correlator output (peak-lag rule).

Derivation. At the (noise-free) peak lags τ the correlator outputs are y_c = y_c⁰ + n_c for the
channels c ∈ {sum, lr, bt}, each a vector over the L LEDs. The noise term of LED k is

    n_ck = Σ_n z_c[n] ref_k[n − τ_k] = (2/N_p) Re Σ_m Z_c[m] conj(REF_k[m]) e^{j2π m τ_k / N_p},

with Z_c the DFT of the (period-averaged) channel noise. Its DFT bins are independent circular
Gaussians with E[Z_c conj Z_c'] = N_p² S_cc'(f_m) Δf / 2 (S_cc' the one-sided cross-PSD), hence

    Cov(n_ck, n_c'l) = Σ_m S_cc'(f_m) Δf · Re( conj(REF_k[m]) REF_l[m] e^{j2π m (τ_k − τ_l)/N_p} ).

The amplitudes are a_c = M⁻¹ y_c (decorrelator; M = diag ρ_kk without MAI removal), so
Cov(a_c, a_c') = M⁻¹ C_cc' M⁻ᵀ. Linear error propagation through p_x = a_lr / a_sum gives

    σ²(p_x) = [Var(a_lr) − 2 p_x Cov(a_lr, a_sum) + p_x² Var(a_sum)] / a_sum²,

and the same with bt for p_y. In ``snr`` mode with the ``sum`` reference the channel noises are
independent with equal PSD S = P_n / B, so for one LED alone this is σ(p_x) = σ_n √(1 + p_x²) / |s|,
with σ_n² = S Δf Σ_m |REF_k|² the correlator noise variance and s the noise-free correlator peak;
the other references (:mod:`~qadasim.signal.noise`) give each channel its own flat PSD (``measured``,
``led``, ``matched``) or a PSD per quadrant (``quadrant``). Per-quadrant PSDs (``quadrant``, and
``physical`` mode) combine like the signals, S_cc' = Σ_j H_cj H_c'j S_j (Cov(lr, sum) ≠ 0 when the
quadrant currents differ). The ADC's quantization is added as white noise of variance step_c²/12
over [0, f_s/2] (step_c of channel c, referred to the combination) when the noise at its input
spans at least one step (dithered; with less noise
the quantization error is a fixed distortion of the noise-free record, a bias and no spread).
The approximation is first order in the noise (relative error ~ (σ/s)²) and
ignores peak-lag errors (lags are taken at their noise-free values).

==============  ====================================================
response        ChannelResponse (P poses)
scene           Scene
snr_db, noise   overrides as in :func:`~qadasim.signal.measure` (and ``snr_reference``)
returns         (σ_px, σ_py) each (P, L) [-]; NaN where the LED did not render
==============  ====================================================
"""
from __future__ import annotations

import numpy as np

from ..channel import ChannelResponse
from ..config import Scene
from .frontend import channel_steps, combination_matrix
from .gain import prepare
from .noise import quadrant_noise_psd
from .records import channel_noise_var, clean_records

__all__ = ["predict_ratio_std"]


def predict_ratio_std(response: ChannelResponse, scene: Scene, snr_db: float | None = None,
                      noise: str | None = None, snr_reference: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """σ(p_x), σ(p_y) per pose and LED from linear noise propagation (module docstring)."""
    s, plan, mode, _, _ = prepare(response, scene, snr_db, noise, "peak-lag", snr_reference)
    Q = response.n_quadrants
    H = combination_matrix(Q)
    if H.shape[0] != 3:
        raise ValueError("predict_ratio_std: needs a four-quadrant receiver")
    P, L, n_p = response.n_poses, plan.n_leds, plan.n_period
    idx = np.arange(P)
    cl = clean_records(plan, response, scene, idx, mode)
    lo, hi = plan.noise_band
    df = plan.fs / n_p
    m = np.arange(lo, hi + 1)
    avg = float(s.periods)
    # ---------------------------------------------------------------- channel cross-PSDs (P, C, C, K)
    C = 3
    psd = cl.noise_psd
    if psd is None:
        S = np.zeros((P, C, C, m.size))
    else:
        # the noise PSD on the period's bins m (flat, or physical and sampled on the record's bins)
        if psd.ndim == 2:
            psd = psd[..., None] * np.ones(m.size)
        else:
            psd = quadrant_noise_psd(s, cl.dc_current, m * df)
        psd = psd / avg
        if cl.noise_on_quadrants:
            S = np.einsum("cj,dj,pjk->pcdk", H, H, psd)
        else:
            S = np.einsum("cd,pck->pcdk", np.eye(C), psd)
    if s.adc.enabled:
        steps = channel_steps(s, C)
        var = channel_noise_var(plan, cl.noise_psd, cl.noise_on_quadrants, H)
        dith = np.zeros(C, bool) if var is None else np.all(np.sqrt(var) >= steps[None], axis=0)
        q = np.where(dith, steps ** 2 / 12.0 / (plan.fs / 2) / avg, 0.0)
        S = S + np.einsum("c,cd->cd", q, np.eye(C))[None, :, :, None]
    # ---------------------------------------------------------------- correlator noise covariance
    lags = np.argmax(cl.corr[:, 0], axis=-1)                                  # (P, L) noise-free lags
    ref = plan.ref_spec[:, lo:hi + 1]                                         # (L, K)
    ph = np.exp(2j * np.pi * m[None, None, :] * lags[:, :, None] / n_p)       # (P, L, K)
    u = np.conj(ref)[None] * ph                                               # conj(REF_k) e^{jθ_k}
    G = np.real(np.einsum("pkm,plm->pklm", u, np.conj(u)))                    # (P, L, L, K)
    Cn = np.einsum("pcdm,pklm->pcdkl", S, G) * df                             # (P, C, C, L, L)
    # ---------------------------------------------------------------- amplitudes and propagation
    k = np.arange(L)
    dlag = (lags[:, :, None] - lags[:, None, :]) % n_p
    Mmat = plan.rho[k[:, None], k[None, :], dlag]                              # (P, L, L)
    if not s.mai_cancellation:
        Mmat = Mmat * np.eye(L)
    Minv = np.linalg.inv(Mmat)
    y0 = np.stack([cl.corr[:, c][np.arange(P)[:, None], k[None, :], lags] for c in range(C)], 1)   # (P, C, L)
    a0 = np.einsum("pkl,pcl->pck", Minv, y0)
    Ca = np.einsum("pik,pcdkl,pjl->pcdij", Minv, Cn, Minv)                    # (P, C, C, L, L)
    var = np.diagonal(Ca, axis1=-2, axis2=-1)                                 # (P, C, C, L)
    out = []
    for c in (1, 2):
        p = a0[:, c] / a0[:, 0]
        v = var[:, c, c] - 2 * p * var[:, c, 0] + p ** 2 * var[:, 0, 0]
        out.append(np.where(response.status == 0, np.sqrt(np.clip(v, 0, None)) / np.abs(a0[:, 0]), np.nan))
    return out[0], out[1]
