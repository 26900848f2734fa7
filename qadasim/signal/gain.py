"""Front-end gain that fits the ADC (``signal.gain = "auto"``, the default).

An engineer sets the transimpedance so that the brightest signal the receiver will see fills the
converter without clipping. qadasim does the same from the scene: over the scene's pose grid (its
positions at the grid's height, receiver level and unrotated for V_sum; every other position at
every 15° of yaw for V_lr and V_bt, which turn with the receiver) and, with ``gain_poses =
"call"``, every pose of the call that the grid does not stand for (:func:`beyond_grid`: at another
height, tilted or outside the grid's rectangle, rendered as posed for all three channels) it
renders the light, builds the noise-free acquired records V_sum, V_lr, V_bt of all LEDs at once
with the scene's codes and modulation (band-passed as the ADC sees them), and takes

    R_f = the gain with   max over poses of ( max_t |V_sum(t)| + 4 σ_sum ) = f · FS/2,
    G_d = f · FS/2 / max over poses and c ∈ {lr, bt} of ( max_t |V_c(t)| + 4 σ_c )   (at that R_f)

with f = ``gain_fill``, FS the ADC's input span (its range is [−FS/2, +FS/2)), σ_c the noise
standard deviation per sample of channel c at that gain under the call's noise settings (0 with
noise ``none``; ∝ R_f in mode ``snr``; shot, feedback-resistor and amplifier noise in mode
``physical``, so σ_c² is a quadratic in R_f) and G_d the gain of the difference stages
(:mod:`~qadasim.signal.frontend`): V_lr and V_bt are about a third of V_sum at the paper's poses,
so with G_d = 1 they would use a third of the converter. The records are linear in R_f, so the
left side increases with R_f and bisection finds the gain.

* With ``gain_poses = "grid"`` (the default) the gain is a property of the scene and the settings,
  not of the poses a call renders: a call whose poses leave the grid (another height, a tilt) can
  clip, and its reasons say ``clipped``. With ``"call"`` it also covers the call's poses: ``over``
  (a study passes all of its poses, so that every chunk gets the same R_f), by default the
  response's. A call whose poses the grid stands for gets the grid's gain either way. Poses beyond
  the grid cost about 0.1 ms each (the analytic engine); at most :data:`MAX_BEYOND` are taken.
  Whether the ADC is enabled does not change the gain, so ``adc.enabled = false`` isolates the
  quantization.
* Light: the analytic engine (line of sight); a mesh aperture (ray tracer only) is replaced by the
  square hole of its side for this, which passes at least as much light. In a room, the response's
  engine adds its reflected light (2–3 × the direct light in the paper's room) as its
  ``gain_coverage`` says (:class:`~qadasim.engines.base.Engine`), with its ``gain_options``:
  ``"extremes"`` (the ray tracer: the brightest grid pose, the one nearest the grid's centre and
  the grid's four corners — and of the poses beyond the grid the brightest and those nearest the
  grid's corners — are rendered again with the response's bounces, direct samples, source
  and multipath estimator, seed 0, and the peak is taken over both renders) or ``"grid"`` (the
  hybrid engine: the whole grid and the poses beyond it, at its probe planes — the response's
  heights, so its grid already stands at the call's height). V_lr and V_bt keep the gain set on
  the line-of-sight grid: reflected light from near walls can take them above the fill (0.90 of
  FS/2 at the corners of the twin's room, ρ = 0.5), still inside the range.
* DC headroom: with rails and a DC-coupled front end (``signal.hardware.front_end``), R_f is also
  at most the gain that keeps every TIA output — DC of the LEDs, ambient light and dark current,
  plus the LEDs' swing, at the worst gain tolerance and offset — within ``gain_fill`` of the rail.

=================  ===============================================================
scene              :class:`~qadasim.config.Scene` (LEDs, receiver, room, grid)
s                  the resolved :class:`~qadasim.config.SignalSettings` of the call
engine             engine of the response the chain will process
options            the options the engine renders the gain's poses with (in a room)
over               (N, 6) with ``gain_poses = "call"``: the poses to cover besides the grid [m, rad]
returns            :class:`GainChoice`
=================  ===============================================================
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..channel import ChannelResponse
from ..config import QADA, Scene, SignalSettings
from ..engines import get_engine, render
from ..errors import InputError, OptionsError, ResourceError
from . import channel as chan
from .electronics import passes, quadrant_transfer
from .frontend import combination_matrix
from .noise import quadrant_noise_psd
from .records import Plan, channel_noise_var, front_end, make_plan, noise_psd, noise_record, resolve_settings

__all__ = ["GainChoice", "MAX_BEYOND", "NOISE_SIGMAS", "YAWS_DEG", "auto_gain", "beyond_grid", "choose_gain",
           "prepare"]

#: noise standard deviations kept free above the largest noise-free sample
NOISE_SIGMAS = 4.0
#: most poses beyond the grid the gain renders (``gain_poses = "call"``; ~0.1 ms each: ~5 s)
MAX_BEYOND = 50_000

_CACHE: dict[str, "GainChoice"] = {}


@dataclass(frozen=True)
class GainChoice:
    """The chosen TIA gain and what it was chosen on.

    ==============  ===============================================================
    gain_v_per_a    R_f [V/A]
    difference_gain G_d of the V_lr, V_bt stages [-]
    fill            target fraction of FS/2 (``gain_fill``) [-]
    peak_v          largest noise-free sample of V_sum over the grid at R_f [V]
    noise_std_v     σ of V_sum at that pose [V]
    pose            (6,) the pose that sets R_f [m, rad]
    engine          the light it was chosen on (``"analytic"``, ``"analytic (square hole)"`` or the
                    engine whose reflected light was added)
    beyond_grid     poses beyond the grid it also covers (``gain_poses = "call"``; 0: the grid alone)
    ==============  ===============================================================
    """

    gain_v_per_a: float
    difference_gain: float
    fill: float
    peak_v: float
    noise_std_v: float
    pose: tuple[float, ...]
    engine: str
    beyond_grid: int = 0

    def to_json(self) -> dict[str, Any]:
        return {"gain_v_per_a": self.gain_v_per_a, "difference_gain": self.difference_gain, "fill": self.fill,
                "peak_v": self.peak_v, "noise_std_v": self.noise_std_v, "pose": list(self.pose),
                "engine": self.engine, "beyond_grid": self.beyond_grid}


#: yaws at which the difference channels are checked (V_sum does not depend on the yaw) [deg]
YAWS_DEG = tuple(range(0, 360, 15))
_CHUNK = 1024


def _grid_poses(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """The grid's positions unrotated, and a grid of every other position (ends kept) × :data:`YAWS_DEG`."""
    g = scene.grid
    pts = g.points()
    xs, ys = np.unique(np.round(pts[:, 0], 12)), np.unique(np.round(pts[:, 1], 12))
    sub = lambda v: v[sorted(set(range(0, len(v), 2)) | {len(v) - 1})]
    X, Y = np.meshgrid(sub(xs), sub(ys), indexing="xy")
    pos = np.c_[X.ravel(), Y.ravel(), np.full(X.size, g.z_m)]
    yaw = np.radians(np.array(YAWS_DEG, float))
    rot = np.c_[np.repeat(pos, len(yaw), 0), np.zeros((len(pos) * len(yaw), 2)), np.tile(yaw, len(pos))]
    return np.c_[pts, np.zeros((len(pts), 3))], rot


def beyond_grid(scene: Scene, poses) -> np.ndarray:
    """The distinct poses of ``poses`` (N, 6) [m, rad] the scene's grid does not stand for: off its
    height, tilted (α or β ≠ 0), or outside its rectangle. A level pose at the grid's height inside
    it is covered (V_sum does not depend on the yaw; V_lr and V_bt are checked every 15°)."""
    p = np.asarray(poses, float).reshape(-1, 6)
    g, tol = scene.grid, 1e-9
    pts = g.points()
    lo, hi = pts[:, :2].min(0) - tol, pts[:, :2].max(0) + tol
    tilt = np.abs(np.angle(np.exp(1j * p[:, 3:5]))).max(1)          # wrapped: 2π is level
    inside = (np.abs(p[:, 2] - g.z_m) <= tol) & (tilt <= tol) & np.all((p[:, :2] >= lo) & (p[:, :2] <= hi), 1)
    out = np.unique(np.round(p[~inside], 9), axis=0)                # a study repeats its positions per yaw
    if len(out) > MAX_BEYOND:
        raise ResourceError(f"signal.gain_poses: {len(out):,} poses beyond the scene's grid, more than the "
                            f"{MAX_BEYOND:,} the automatic gain renders; state a [grid] at the poses' height, or "
                            "set gain = 'fixed'")
    return out


def _levels(scene: Scene, s: SignalSettings, response, tia: list | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Peak |sample| (P, C) at R_f = 1 V/A and the coefficients (3, P, C) of σ_c²(R_f) = a R_f² + b R_f + c;
    ``tia`` collects each pose's largest TIA output at R_f = 1 (DC and the LEDs' swing, (P,)) [V]."""
    codes = tuple(int(l.code) for l in scene.leds)
    H = combination_matrix(response.n_quadrants)
    need_q = s.noise.mode == "snr" and s.noise.snr_reference == "quadrant"
    s1 = s.model_copy(update={"gain": "fixed", "gain_v_per_a": 1.0, "difference_gain": 1.0})
    plan = make_plan(s1, codes)
    kk = np.arange(len(codes))
    peaks, coefs = [], []
    for c0 in range(0, response.n_poses, _CHUNK):
        idx = np.arange(c0, min(response.n_poses, c0 + _CHUNK))
        f = front_end(plan, response, scene, idx, "dc", quadrants=need_q)
        peaks.append(np.abs(f.time).max(-1))
        if tia is not None:
            tia.append((f.dc + s.modulation_depth * f.cur.sum(1)).max(-1))
        coef = np.zeros((3,) + peaks[-1].shape)
        if s.noise.mode == "snr":                  # the records, hence the noise, scale with R_f
            psd, on_q = noise_psd(plan, f, f.A[:, 0] * plan.rho[kk, kk, 0][None])
            coef[0] = channel_noise_var(plan, psd, on_q, H)
        elif s.noise.mode == "physical":           # shot ∝ R_f², thermal ∝ R_f, e_n ∝ 1: three gains fix it
            n, (lo, hi), _ = noise_record(plan)
            v = [channel_noise_var(plan, quadrant_noise_psd(s1.model_copy(update={"gain_v_per_a": g}), f.dc,
                                                            plan.freqs(n, lo, hi)), True, H) for g in (1.0, 2.0, 3.0)]
            coef[0] = (v[2] - 2 * v[1] + v[0]) / 2.0
            coef[1] = v[1] - v[0] - 3 * coef[0]
            coef[2] = v[0] - coef[0] - coef[1]
        coefs.append(coef)
    return np.concatenate(peaks), np.concatenate(coefs, axis=1)


def _solve(peak: np.ndarray, coef: np.ndarray, target: float, cap: float | None = None
           ) -> tuple[float, float, int, int]:
    """R_f from V_sum (column 0), at most ``cap``, then G_d from the other columns (module docstring);
    returns (R_f, G_d, pose index of R_f, flat index (pose, channel) of G_d)."""
    def top(g, cols):
        sd = np.sqrt(np.clip(coef[0][:, cols] * g * g + coef[1][:, cols] * g + coef[2][:, cols], 0.0, None))
        return g * peak[:, cols] + NOISE_SIGMAS * sd

    s0 = slice(0, 1)
    lo, hi = 1e-6, 1e15
    if top(lo, s0).max() >= target:
        raise InputError("signal.gain: even R_f = 1e-6 V/A leaves no room in the ADC for this scene's "
                         "noise; raise adc.full_scale_v or set gain = 'fixed'")
    if top(hi, s0).max() <= target:
        raise InputError("signal.gain: 'auto' finds no light on the scene's grid; set gain = 'fixed'")
    for _ in range(200):                                     # bisection in log g
        mid = np.sqrt(lo * hi)
        if top(mid, s0).max() <= target:
            lo = mid
        else:
            hi = mid
        if hi / lo < 1 + 1e-12:
            break
    if cap is not None and cap < lo:
        lo = cap
    p_sum = int(np.argmax(top(lo, s0)))
    if peak.shape[1] == 1:
        return lo, 1.0, p_sum, p_sum
    d = top(lo, slice(1, None))
    return lo, float(target / d.max()), p_sum, int(np.argmax(d))


def _tone_peak(scene: Scene, s: SignalSettings, n_quadrants: int) -> float:
    """Largest swing of V_sum at R_f = 1 V/A from the declared interference lines that the pass band
    lets through (they add to the codes at the ADC) [V]."""
    tones = s.hardware.interference.tones
    if not tones:
        return 0.0
    plan = make_plan(s, tuple(int(l.code) for l in scene.leds))
    f = np.array([t[0] for t in tones])
    dep = np.array([t[1] for t in tones])
    amb = chan.ambient_current_a(scene, s, n_quadrants)
    G = np.abs(quadrant_transfer(s, None, f)[0]) / s.gain_v_per_a
    return float(n_quadrants * amb * (dep * G * passes(s, plan.band, plan.n_period, f)).sum())


def _dc_cap(s: SignalSettings, tia_v: np.ndarray) -> float | None:
    """The largest R_f whose TIA outputs stay within ``gain_fill`` of the rails at every gain pose
    (DC-coupled front ends with rails only): the DC of the LEDs, ambient light and dark current plus
    the LEDs' swing, with the gain tolerance and the offset bound taken at their worst."""
    fe, tol = s.hardware.front_end, s.hardware.tolerances
    if fe.rail_v is None or fe.coupling != "dc" or not tia_v.size or tia_v.max() <= 0:
        return None
    room = s.gain_fill * fe.rail_v - fe.offset_v
    if room <= 0:
        raise InputError(f"signal.hardware.front_end.offset_v: {fe.offset_v:g} V leaves no room within "
                         f"gain_fill × rail_v = {s.gain_fill * fe.rail_v:g} V")
    return float(room / (tia_v.max() * (1.0 + tol.quadrant_gain)))


def auto_gain(scene: Scene, s: SignalSettings, response: ChannelResponse | None = None,
              over: np.ndarray | None = None) -> GainChoice:
    """The automatic TIA gain of ``scene`` under settings ``s`` (module docstring; cached).
    ``response``: the response the chain will process; in a room, its engine's reflected light is
    added as the engine's ``gain_coverage`` says (None: the line of sight alone). ``over``: with
    ``gain_poses = "call"``, the poses to cover besides the grid (None: the response's)."""
    eng = get_engine(response.engine if response is not None else "analytic")
    cover = eng.gain_coverage if scene.room is not None else None
    options = eng.gain_options(response) if cover is not None else None
    flat, yawed = _grid_poses(scene)
    extra, heights = np.zeros((0, 6)), None
    if s.gain_poses == "call":
        over = response.poses if over is None and response is not None else over
        extra = beyond_grid(scene, np.zeros((0, 6)) if over is None else over)
        heights = None if over is None else np.asarray(over, float).reshape(-1, 6)[:, 2]
    poses = np.concatenate([flat, yawed, extra])
    at = eng.gain_poses(poses, response, heights) if cover == "grid" else poses
    key = json.dumps([scene.model_dump(mode="json"),
                      s.model_dump(mode="json", exclude={"gain", "gain_v_per_a", "difference_gain"}), eng.name, cover,
                      None if cover is None else options.model_dump(mode="json"),
                      hashlib.sha256(at.tobytes()).hexdigest()], sort_keys=True, default=str)
    if key in _CACHE:
        return _CACHE[key]
    mesh = isinstance(scene.receiver, QADA) and not scene.receiver.aperture.analytic
    # a mesh hole is ray-traced only: its grid is rendered with the square hole of its side, which
    # lets at least as much light through as the round or chamfered holes it stands for
    square = scene.replace("receiver.aperture", scene.receiver.aperture.as_square().model_dump(mode="json")) if mesh else scene
    if cover == "grid":     # every grid pose with the engine's reflected light at once
        resp = render(square, at, engine=eng.name, options=options)
    else:
        resp = render(square, poses)
    tia: list = []
    peak, coef = _levels(scene, s, resp, tia)
    n_grid = len(flat) + len(yawed)
    peak[len(flat):n_grid, 0] = 0.0                     # V_sum from the unrotated grid (yaw does not change it)
    tone = _tone_peak(scene, s, resp.n_quadrants)
    peak[:len(flat), 0] += tone
    peak[n_grid:, 0] += tone                            # the poses beyond the grid: every channel as posed
    used = "analytic (square hole)" if mesh else "analytic"
    if cover == "grid":
        used = eng.name
    if cover == "extremes":
        tot = resp.power_w[:len(flat)].sum((1, 2))
        xs, ys = flat[:, 0], flat[:, 1]
        centre = np.argmin(np.hypot(xs - np.mean(scene.grid.x_m), ys - np.mean(scene.grid.y_m)))
        corners = [int(np.argmin(np.hypot(xs - x, ys - y))) for x in scene.grid.x_m for y in scene.grid.y_m]
        pick = sorted({int(np.argmax(tot)), int(centre), *corners})
        again = flat[pick]
        if len(extra):      # beyond the grid: its brightest pose and those nearest the grid's corners
            tot = resp.power_w[n_grid:].sum((1, 2))
            xs, ys = extra[:, 0], extra[:, 1]
            near = [int(np.argmin(np.hypot(xs - x, ys - y))) for x in scene.grid.x_m for y in scene.grid.y_m]
            again = np.concatenate([again, extra[sorted({int(np.argmax(tot)), *near})]])
        rt = render(scene, again, engine=eng.name, options=options)
        p2, c2 = _levels(scene, s, rt, tia)
        p2[:, 0] += _tone_peak(scene, s, rt.n_quadrants)
        poses = np.concatenate([poses, again])
        peak, coef = np.concatenate([peak, p2]), np.concatenate([coef, c2], axis=1)
        used = eng.name
    target = s.gain_fill * 0.5 * s.adc.full_scale_v
    g, gd, p, _ = _solve(peak, coef, target, _dc_cap(s, np.concatenate(tia)))
    sd = float(np.sqrt(max(coef[0, p, 0] * g * g + coef[1, p, 0] * g + coef[2, p, 0], 0.0)))
    out = GainChoice(gain_v_per_a=float(g), difference_gain=gd, fill=float(s.gain_fill),
                     peak_v=float(g * peak[p, 0]), noise_std_v=sd, pose=tuple(float(v) for v in poses[p]),
                     engine=used, beyond_grid=len(extra))
    if len(_CACHE) > 64:
        _CACHE.clear()
    _CACHE[key] = out
    return out


def choose_gain(scene: Scene, s: SignalSettings, response, over: np.ndarray | None = None
                ) -> tuple[SignalSettings, GainChoice | None]:
    """Settings with R_f resolved (``gain = "fixed"``, ``gain_v_per_a`` set) and the choice made
    (None when the gain was fixed already); ``over`` as :func:`auto_gain`'s."""
    if s.gain != "auto":
        return s, None
    ch = auto_gain(scene, s, response, over)
    d = s.model_dump()
    d.update(gain="fixed", gain_v_per_a=ch.gain_v_per_a, difference_gain=ch.difference_gain)
    return SignalSettings.model_validate(d), ch


def prepare(response, scene: Scene, snr_db=None, noise=None, ratio_rule=None, snr_reference=None, over=None
            ) -> tuple[SignalSettings, Plan, str, float | None, GainChoice | None]:
    """What a call fixes before drawing noise: the settings (overrides applied, gain resolved), the
    plan, the channel mode and delay spread, and the gain choice (None for a fixed gain); ``over``:
    the poses a ``gain_poses = "call"`` gain covers besides the grid (None: the response's)."""
    s = resolve_settings(scene, snr_db, noise, ratio_rule, snr_reference)
    if not isinstance(response, ChannelResponse):
        raise OptionsError(f"response: a ChannelResponse (from render), got {type(response).__name__}")
    if len(scene.leds) != len(response.led_ids):
        raise InputError(f"response: rendered for {len(response.led_ids)} LEDs, the scene has {len(scene.leds)}")
    s, ch = choose_gain(scene, s, response, over)
    plan = make_plan(s, tuple(int(l.code) for l in scene.leds))
    mode, spread = chan.choose_mode(response, s)
    return s, plan, mode, spread, ch
