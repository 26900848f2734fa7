"""Channel exports: the rendered channel as flat tables (CSV, NPZ, HDF5) and the DC-gain map files.

Flat CIR table (``.csv``; one row per pose, LED, element and non-empty delay bin):
``pose_id, x_m, y_m, z_m, alpha_deg, beta_deg, gamma_deg, led, element, bin, delay_s, power_w``
where ``delay_s`` is the bin's start (bin k spans [k, k + 1)·cir_bin_s) and ``element`` is Q1…Q4 or
PD. ``.npz`` holds the arrays themselves (``power_w``, ``direct_w``, ``multipath_w``,
``multipath_tail_w``, ``stderr_w``, ``cir_w``, ``poses``, the DC gains ``h_*``) with their units in
``units``.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..channel import STATUS, ChannelResponse, delay_statistics
from ..config import Scene
from ..config.scene import MAX_GRID_POINTS
from ..engines import render
from ..errors import ResourceError

__all__ = ["EXPORT_SUFFIXES", "write_channel", "channel_summary", "write_channel_map", "channel_grid", "channel_map"]

EXPORT_SUFFIXES = (".npz", ".csv")     # .mat and .h5: qadasim.report.export


def _elements(resp: ChannelResponse) -> list[str]:
    return ["Q1", "Q2", "Q3", "Q4"] if resp.n_quadrants == 4 else ["PD"]


def _arrays(resp: ChannelResponse) -> dict[str, np.ndarray]:
    out = {"poses": resp.poses, "power_w": resp.power_w, "direct_w": resp.direct_w, "stderr_w": resp.stderr_w,
           "status": resp.status, "led_ids": np.array(resp.led_ids)}
    for k in ("multipath_w", "multipath_tail_w", "cir_w"):
        v = getattr(resp, k)
        if v is not None:
            out[k] = v
    if resp.cir_bin_s is not None:
        out["cir_bin_s"] = np.array(resp.cir_bin_s)
    if resp.led_power_w is not None:
        for k, v in resp.dc_gain().items():
            out[f"h_{k}"] = v
    return out


UNITS = {"poses": "m, rad (x, y, z, alpha, beta, gamma)", "power_w": "W", "direct_w": "W", "stderr_w": "W",
         "multipath_w": "W (pose, led, element, order 1..B)", "multipath_tail_w": "W", "cir_w": "W per delay bin",
         "cir_bin_s": "s", "status": "code (see qadasim.channel.STATUS)", "h_los": "-", "h_orders": "-",
         "h_tail": "-", "h_reflected": "-", "h_total": "-", "h_stderr": "-"}


def write_channel(resp: ChannelResponse, path: str | Path) -> Path:
    """Write the response to ``path``, by its suffix: ``.npz`` or ``.csv`` (flat CIR)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npz":
        arrays = _arrays(resp)
        with path.open("wb") as fh:     # a file, not a name: numpy would add ".npz" to "r.NPZ"
            np.savez_compressed(fh, units=json.dumps({k: UNITS.get(k, "") for k in arrays}), **arrays)
    elif suffix == ".csv":
        _write_csv(resp, path)
    else:
        raise ValueError(f"{path}: unknown export format {suffix!r}; use one of {', '.join(EXPORT_SUFFIXES)}")
    return path


def _write_csv(resp: ChannelResponse, path: Path) -> None:
    if resp.cir_w is None:
        raise ValueError(f"{path}: the flat CIR table needs a CIR (render with engine='raytrace')")
    el = _elements(resp)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["pose_id", "x_m", "y_m", "z_m", "alpha_deg", "beta_deg", "gamma_deg", "led", "element", "bin",
                    "delay_s", "power_w"])
        for p, l, j, k in zip(*np.nonzero(resp.cir_w > 0)):
            x = resp.poses[p]
            w.writerow([p, *(f"{v:.9g}" for v in x[:3]), *(f"{np.degrees(v):.9g}" for v in x[3:]), resp.led_ids[l],
                        el[j], k, f"{k * resp.cir_bin_s:.9g}", f"{resp.cir_w[p, l, j, k]:.9g}"])


def channel_summary(resp: ChannelResponse) -> dict[str, Any]:
    """Per pose and LED, summed over the elements: DC gains by order, delays (JSON-ready)."""
    h = resp.dc_gain()
    d = delay_statistics(resp.cir_w.sum(2), resp.cir_bin_s) if resp.cir_w is not None else None   # all elements
    poses = []
    for p in range(resp.n_poses):
        x = resp.poses[p]
        leds = []
        for k, lid in enumerate(resp.led_ids):
            rec = {"id": lid, "status": STATUS[int(resp.status[p, k])],
                   "h_los": float(h["los"][p, k].sum()), "h_orders": h["orders"][p, k].sum(0).tolist(),
                   "h_tail": float(h["tail"][p, k].sum()), "h_total": float(h["total"][p, k].sum()),
                   "h_stderr": float(np.sqrt((h["stderr"][p, k] ** 2).sum()))}
            if d is not None:
                rec |= {key + "_s": (None if not np.isfinite(v := float(d[key][p, k])) else v)
                        for key in ("first", "mean_excess", "rms_spread")}
            leds.append(rec)
        poses.append({"pose": {"x": float(x[0]), "y": float(x[1]), "z": float(x[2]),
                               "alpha_deg": float(np.degrees(x[3])), "beta_deg": float(np.degrees(x[4])),
                               "gamma_deg": float(np.degrees(x[5]))}, "leds": leds})
    return {"elements": _elements(resp), "cir_bin_s": resp.cir_bin_s, "engine": resp.engine, "poses": poses}


def write_channel_map(resp: ChannelResponse, xs: np.ndarray, ys: np.ndarray, out_dir: str | Path,
                      scene_name: str) -> list[Path]:
    """``channel.json`` (:func:`channel_summary`), ``channel.npz`` and ``dc_gain_map.png`` for a
    response rendered on the grid ``xs`` × ``ys`` (x fastest) [m]."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    s = channel_summary(resp) | {"scene": scene_name, "grid": {"x_m": list(map(float, xs)), "y_m": list(map(float, ys))},
                                 "units": "DC gains [-], delays [s], positions [m]"}
    (out / "channel.json").write_text(json.dumps(s, indent=1, allow_nan=False) + "\n")
    files = [out / "channel.json", write_channel(resp, out / "channel.npz")]
    h = resp.dc_gain()
    shape = (len(ys), len(xs))
    maps = {"LOS": h["los"].sum((1, 2)).reshape(shape), "reflected": h["reflected"].sum((1, 2)).reshape(shape),
            "total": h["total"].sum((1, 2)).reshape(shape)}
    from ..plots.channel import dc_gain_map     # matplotlib: only for the map

    fig = dc_gain_map(xs, ys, maps, f"{scene_name}: DC gain H(0), all LEDs, summed over the elements")
    fig.savefig(out / "dc_gain_map.png", dpi=120)
    files.append(out / "dc_gain_map.png")
    return files


def channel_grid(scene: Scene, step_m: float | None = None, height_m: float | None = None,
                 engine: str = "analytic", options=None) -> tuple[ChannelResponse, np.ndarray, np.ndarray]:
    """The VLC channel over the scene's floor grid (its step, or ``step_m`` [m]; its height, or
    ``height_m`` [m]), receivers level and unturned, rendered by ``engine``: the response and the
    grid's axes xs, ys [m] (x fastest)."""
    g = scene.grid if step_m is None else scene.grid.model_copy(update={"step_m": step_m})
    try:
        size = float(g.size)
    except OverflowError:           # a step so small that the count is not even a float
        size = math.inf
    if size > MAX_GRID_POINTS:      # model_copy skips the grid's own check: the points would fill the memory
        span = (g.x_m[1] - g.x_m[0]) * (g.y_m[1] - g.y_m[0])
        least = max(span / MAX_GRID_POINTS, 1e-12) ** 0.5
        e = 10.0 ** (math.floor(math.log10(least)) - 1)
        least = math.ceil(least / e) * e                    # two digits, rounded up
        while g.model_copy(update={"step_m": least}).size > MAX_GRID_POINTS:
            least += e
        many = f"{size:.3g}" if size < 1e300 else "over 1e300"
        raise ResourceError(f"step_m (--step): {step_m:g} m gives {many} grid points over x {list(g.x_m)} m × "
                            f"y {list(g.y_m)} m, beyond the bound of {MAX_GRID_POINTS:,}; use a step of at "
                            f"least {least:.3g} m")
    z = g.z_m if height_m is None else height_m
    pts = g.points()
    xs, ys = np.unique(pts[:, 0]), np.unique(pts[:, 1])
    poses = np.column_stack([pts[:, :2], np.full(len(pts), z), np.zeros((len(pts), 3))])
    return render(scene, poses, engine=engine, options=options), xs, ys


def channel_map(scene: Scene, out_dir: str | Path, step_m: float | None = None, height_m: float | None = None,
                engine: str = "analytic", options=None) -> list[Path]:
    """:func:`channel_grid` written by :func:`write_channel_map`."""
    resp, xs, ys = channel_grid(scene, step_m, height_m, engine, options)
    return write_channel_map(resp, xs, ys, out_dir, scene.name)
