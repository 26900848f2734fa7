"""The hand-off type between engines and the signal chain: optical power per pose, LED and quadrant."""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .geometry import as_poses
from .sensor.qada import ratios

__all__ = ["ChannelResponse", "STATUS", "STATUS_CODE", "status_name", "delay_statistics"]

#: per (pose, LED) status codes; anything but ``ok`` means the LED gives no usable measurement
STATUS = {
    0: "ok",
    1: "behind",        # LED below the receiver's horizon (z_cam ≤ 0)
    2: "not_emitted",   # receiver outside the LED's emission pattern (I = 0)
    3: "outside_fov",   # LED above the horizon but the spot misses the diode
    4: "occluded",      # line of sight blocked by room geometry
    5: "outside_room",  # the receiver lies outside the room box or under its floor (every engine)
}
STATUS_CODE = {v: k for k, v in STATUS.items()}


def status_name(code: np.ndarray) -> np.ndarray:
    return np.vectorize(STATUS.get, otypes=[object])(code)


def delay_statistics(cir: np.ndarray, bin_s: float) -> dict[str, np.ndarray]:
    """Delay statistics of impulse responses ``cir`` (..., T) [W per bin] [s]: ``first`` arrival,
    ``mean`` delay τ̄ = Σ τ h / Σ h, ``mean_excess`` delay τ̄ − first and ``rms_spread``
    √(Σ (τ − τ̄)² h / Σ h), all at bin centres τ_k = (k + ½)·bin_s (so exact to half a bin); NaN
    where the CIR is empty."""
    h = np.asarray(cir, float)
    tau = (np.arange(h.shape[-1]) + 0.5) * bin_s
    tot = h.sum(-1)
    empty = ~(tot > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        mean = (h * tau).sum(-1) / tot
        var = (h * (tau - mean[..., None]) ** 2).sum(-1) / tot
    nz = h > 0
    first = np.where(nz.any(-1), (np.argmax(nz, axis=-1) + 0.5) * bin_s, np.nan)
    return {"first": first, "mean": np.where(empty, np.nan, mean), "mean_excess": np.where(empty, np.nan, mean - first),
            "rms_spread": np.where(empty, np.nan, np.sqrt(np.maximum(var, 0.0)))}


@dataclass
class ChannelResponse:
    """Optical channel for P poses, L LEDs and Q quadrants.

    ===============  ===================================================================
    poses            (P, 6) receiver poses [m, rad]
    led_ids          L LED ids
    power_w          (P, L, Q) total optical power on each quadrant [W]
    current_a        (P, L, Q) photocurrent R_λ · power [A]
    status           (P, L) int status code (:data:`STATUS`)
    direct_w         (P, L, Q) line-of-sight part of ``power_w`` [W]
    multipath_w      (P, L, Q, B) power per reflection order 1..B [W], or None
    multipath_tail_w (P, L, Q) power of all orders after B (``bounces = "all"``) [W], or None
    stderr_w         (P, L, Q) Monte Carlo standard error of ``power_w`` [W]; zeros if exact
    cir_w            (P, L, Q, T) power per delay bin [W], or None
    cir_bin_s        delay-bin width [s]; bin k spans [k, k+1)·cir_bin_s of path delay
    engine           ``"analytic"`` or ``"raytrace"``
    rays_traced      rays launched (ray tracer) [-]
    led_power_w      (L,) optical power of each LED [W] (for the DC gains), or None
    ===============  ===================================================================

    VLC channel quantities: :meth:`dc_gain` (H(0) = P_rx / P_t by order and in total) and
    :meth:`delay_stats` (mean excess delay and RMS delay spread from the CIR).
    """

    poses: np.ndarray
    led_ids: list[str]
    power_w: np.ndarray
    current_a: np.ndarray
    status: np.ndarray
    direct_w: np.ndarray
    multipath_w: np.ndarray | None = None
    multipath_tail_w: np.ndarray | None = None
    stderr_w: np.ndarray | None = None
    cir_w: np.ndarray | None = None
    cir_bin_s: float | None = None
    engine: str = "analytic"
    rays_traced: int = 0
    meta: dict[str, Any] = field(default_factory=dict)
    led_power_w: np.ndarray | None = None

    def __post_init__(self):
        self.poses = as_poses(self.poses)
        if self.stderr_w is None:
            self.stderr_w = np.zeros_like(self.power_w)

    @property
    def n_poses(self) -> int:
        return self.power_w.shape[0]

    @property
    def n_quadrants(self) -> int:
        return self.power_w.shape[2]

    @property
    def ok(self) -> np.ndarray:
        """(P, L) True where the LED gives a usable measurement."""
        return self.status == 0

    def ratios(self) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free (p_x, p_y) per pose and LED (P, L) [-], NaN where the LED is not ``ok``."""
        if self.n_quadrants != 4:
            nan = np.full(self.status.shape, np.nan)
            return nan, nan.copy()
        px, py = ratios(self.power_w)
        return np.where(self.ok, px, np.nan), np.where(self.ok, py, np.nan)

    def subset(self, idx) -> "ChannelResponse":
        """The response for a subset of poses (index or mask on the pose axis)."""
        pick = lambda a: None if a is None else a[idx]
        return replace(self, poses=self.poses[idx], led_ids=list(self.led_ids), power_w=self.power_w[idx],
                       current_a=self.current_a[idx], status=self.status[idx], direct_w=self.direct_w[idx],
                       multipath_w=pick(self.multipath_w), multipath_tail_w=pick(self.multipath_tail_w),
                       stderr_w=pick(self.stderr_w), cir_w=pick(self.cir_w), meta=dict(self.meta))

    # ------------------------------------------------------------------ VLC channel quantities
    def dc_gain(self) -> dict[str, np.ndarray]:
        """DC gains H(0) = P_rx / P_t [-] per pose, LED and element: ``los`` (P, L, Q), ``orders``
        (P, L, Q, B) reflection orders 1..B, ``tail`` (P, L, Q) all further orders (zeros unless
        ``bounces = "all"``), ``reflected`` and ``total`` (P, L, Q), and ``stderr`` of the total."""
        if self.led_power_w is None:
            raise ValueError("dc_gain: the response does not know the LED powers (led_power_w)")
        pt = np.asarray(self.led_power_w, float)[None, :, None]
        orders = (self.multipath_w if self.multipath_w is not None
                  else np.zeros(self.power_w.shape + (0,))) / pt[..., None]
        tail = (self.multipath_tail_w if self.multipath_tail_w is not None else np.zeros_like(self.power_w)) / pt
        los = self.direct_w / pt
        refl = orders.sum(-1) + tail
        return {"los": los, "orders": orders, "tail": tail, "reflected": refl, "total": los + refl,
                "stderr": self.stderr_w / pt}

    def delay_stats(self) -> dict[str, np.ndarray]:
        """:func:`delay_statistics` of the CIR, per pose, LED and element [s]."""
        if self.cir_w is None or self.cir_bin_s is None:
            raise ValueError("delay_stats: no channel impulse response (render with engine='raytrace')")
        return delay_statistics(self.cir_w, self.cir_bin_s)

    def to_json(self, cir: bool = False) -> list[dict[str, Any]]:
        """One JSON-ready dict per pose (keys documented in README, "render JSON")."""
        px, py = self.ratios()
        out = []
        for p in range(self.n_poses):
            x, y, z, a, b, g = self.poses[p]
            rec: dict[str, Any] = {
                "pose": {"x": x, "y": y, "z": z, "alpha_deg": float(np.degrees(a)),
                         "beta_deg": float(np.degrees(b)), "gamma_deg": float(np.degrees(g))},
                "leds": [],
            }
            for k, lid in enumerate(self.led_ids):
                led = {
                    "id": lid,
                    "status": STATUS[int(self.status[p, k])],
                    "power_w": self.power_w[p, k].tolist(),
                    "current_a": self.current_a[p, k].tolist(),
                    "px": None if np.isnan(px[p, k]) else float(px[p, k]),
                    "py": None if np.isnan(py[p, k]) else float(py[p, k]),
                }
                if self.engine != "analytic":
                    led["direct_w"] = self.direct_w[p, k].tolist()
                    led["multipath_w"] = (self.multipath_w[p, k].T.tolist()
                                          if self.multipath_w is not None else [])
                    if self.multipath_tail_w is not None:
                        led["multipath_tail_w"] = self.multipath_tail_w[p, k].tolist()
                    led["stderr_w"] = self.stderr_w[p, k].tolist()
                    if cir and self.cir_w is not None:
                        led["cir_w"] = self.cir_w[p, k].tolist()
                rec["leds"].append(led)
            out.append(rec)
        return out
