"""The hand-off type between engines and the signal chain: optical power per pose, LED and quadrant."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .geometry import as_poses
from .sensor.qada import ratios

__all__ = ["ChannelResponse", "STATUS", "STATUS_CODE", "status_name"]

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
    stderr_w         (P, L, Q) Monte Carlo standard error of ``power_w`` [W]; zeros if exact
    cir_w            (P, L, Q, T) power per delay bin [W], or None
    cir_bin_s        delay-bin width [s]; bin k spans [k, k+1)·cir_bin_s of path delay
    engine           ``"analytic"`` or ``"raytrace"``
    rays_traced      rays launched (ray tracer) [-]
    ===============  ===================================================================
    """

    poses: np.ndarray
    led_ids: list[str]
    power_w: np.ndarray
    current_a: np.ndarray
    status: np.ndarray
    direct_w: np.ndarray
    multipath_w: np.ndarray | None = None
    stderr_w: np.ndarray | None = None
    cir_w: np.ndarray | None = None
    cir_bin_s: float | None = None
    engine: str = "analytic"
    rays_traced: int = 0
    meta: dict[str, Any] = field(default_factory=dict)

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
        return ChannelResponse(self.poses[idx], list(self.led_ids), self.power_w[idx], self.current_a[idx],
                               self.status[idx], self.direct_w[idx], pick(self.multipath_w),
                               pick(self.stderr_w), pick(self.cir_w), self.cir_bin_s, self.engine,
                               self.rays_traced, dict(self.meta))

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
                    led["stderr_w"] = self.stderr_w[p, k].tolist()
                    if cir and self.cir_w is not None:
                        led["cir_w"] = self.cir_w[p, k].tolist()
                rec["leds"].append(led)
            out.append(rec)
        return out
