"""Study report: summary statistics, the paper comparison, figures, and one HTML page.

Data are computed here; the figures are SVG charts from :mod:`qadasim.plots.svg` (no physics
there, and fast: the whole report of the quick study takes well under a second to draw).

Outputs in ``DIR/report/``:

=========================  =======================================================================
file                       content
=========================  =======================================================================
index.html                 the page (:mod:`qadasim.report.pages`): conclusions, settings and
                           provenance, LED positions, tables, figures, links to the data files
summary.md                 the same in Markdown (cells with ``|`` escaped)
summary.json               the numbers: per algorithm (and SNR) the ok rate and error statistics
heatmap_<q>.svg            mean absolute error of quantity q over the floor grid (Figs. 3–5): rows
                           = algorithms (× SNR), columns = γ, one colour scale per quantity
cdf_<alg>.svg              CDFs of the absolute errors per γ (grid) or per point (Figs. 6–10), x
                           ranges shared across algorithms, the paper's §5 figures drawn on them
=========================  =======================================================================
"""
from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..errors import OptionsError, StudyError
from ..plots import svg
from ..study import store
from .pages import Figure, Page, Section, Table, write_page

__all__ = ["load_columns", "summarize", "paper_comparison", "conclusions", "write_report", "PAPER", "QUANTITIES"]

#: (name, column, scale to the display unit, unit)
QUANTITIES = [("x", "err_x_m", 100.0, "cm"), ("y", "err_y_m", 100.0, "cm"), ("z", "err_z_m", 100.0, "cm"),
              ("alpha", "err_alpha_deg", 1.0, "deg"), ("beta", "err_beta_deg", 1.0, "deg"),
              ("gamma", "err_gamma_deg", 1.0, "deg")]
_SYM = {"x": "x", "y": "y", "z": "z", "alpha": "α", "beta": "β", "gamma": "γ"}

#: The seed paper's simulated absolute errors (§5 text; docs/conventions.md §5): values read off its CDFs,
#: "below" bounds for x, y, α, β and typical levels for z and γ.
PAPER = {
    "ippe": {"x": ("<", 10.0), "y": ("<", 10.0), "z": ("≈", 3.0), "alpha": ("<", 1.5), "beta": ("<", 1.5), "gamma": ("≈", 0.2)},
    "rpnp": {"x": ("<", 20.0), "y": ("<", 20.0), "z": ("≈", 7.0), "alpha": ("<", 4.0), "beta": ("<", 4.0), "gamma": ("≈", 0.4)},
    "epnp": {"x": ("<", 10.0), "y": ("<", 10.0), "z": ("≈", 30.0), "alpha": ("<", 1.5), "beta": ("<", 1.5), "gamma": ("≈", 10.0)},
}


def load_columns(out: Path) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """The results table as numpy columns (strings as ``str`` arrays) and its metadata."""
    t = store.read_results(out)
    cols = {}
    for name in t.column_names:
        a = t.column(name).to_numpy(zero_copy_only=False)
        cols[name] = a.astype(str) if a.dtype == object else a
    return cols, store.read_metadata(out)


def _stats(e: np.ndarray) -> dict:
    e = np.abs(e[np.isfinite(e)])
    if e.size == 0:
        return {"n": 0}
    return {"n": int(e.size), "mean": float(e.mean()), "median": float(np.median(e)),
            "p90": float(np.percentile(e, 90)), "max": float(e.max()),
            "mean_stderr": float(e.std(ddof=1) / np.sqrt(e.size)) if e.size > 1 else None}


def _groups(cols) -> list[tuple[str, str, float, np.ndarray]]:
    """(key, algorithm, snr, row mask) per algorithm × noise level, in table order."""
    snrs = np.unique(cols["snr_db"])
    out = []
    for alg in dict.fromkeys(cols["algorithm"]):
        for snr in snrs:
            same = (cols["snr_db"] == snr) | (np.isnan(snr) & np.isnan(cols["snr_db"]))
            key = alg if len(snrs) == 1 else f"{alg}@{snr:g}dB"
            out.append((key, alg, float(snr), (cols["algorithm"] == alg) & same))
    return out


def summarize(cols: dict[str, np.ndarray]) -> dict:
    """Per algorithm (and per noise level): ok rate and absolute-error statistics in cm / deg.
    ``cols`` is a study's results table as columns (:func:`load_columns`)."""
    if not isinstance(cols, Mapping):
        raise OptionsError(f"cols: summarize() needs a study's results as a dict of columns (load_columns(DIR)[0]), "
                           f"got {type(cols).__name__}")
    need = ["algorithm", "snr_db", "ok", "reason", "err_position_m", *(c for _q, c, _s, _u in QUANTITIES)]
    missing = [c for c in need if c not in cols]
    if missing:
        raise OptionsError(f"cols: no column {missing[0]!r} (a study's results table has {', '.join(need)})")
    out = {}
    for key, _alg, _snr, sel in _groups(cols):
        ok = cols["ok"][sel]
        d = {"rows": int(sel.sum()), "ok_rate": float(ok.mean()),
             "reasons": {str(r): int(c) for r, c in zip(*np.unique(cols["reason"][sel][~ok], return_counts=True))}}
        for q, col, scale, unit in QUANTITIES:
            d[f"{q}_{unit}"] = _stats(cols[col][sel][ok] * scale)
        d["position_cm"] = _stats(cols["err_position_m"][sel][ok] * 100)
        if "gain_v_per_a" in cols:      # the front end (signal.gain), its ADC use and clipping
            d["front_end"] = {"gain_v_per_a": float(np.nanmax(cols["gain_v_per_a"][sel])),
                              "difference_gain": float(np.nanmax(cols["difference_gain"][sel])),
                              "adc_utilisation_max": float(np.nanmax(cols["adc_utilisation"][sel])),
                              "clipped_rate": float(np.mean(cols["clipped"][sel]))}
        out[key] = d
    return out


def paper_comparison(summary: dict) -> list[dict]:
    """The paper's §5 numbers next to ours (at 10 dB when several noise levels were run)."""
    rows = []
    for alg, ref in PAPER.items():
        key = alg if alg in summary else f"{alg}@10dB"
        if key not in summary:
            continue
        for q, (rel, val) in ref.items():
            unit = "deg" if q in ("alpha", "beta", "gamma") else "cm"
            s = summary[key][f"{q}_{unit}"]
            med = s.get("median")
            rows.append({"algorithm": key, "quantity": q, "unit": unit, "paper": f"{rel} {val:g}",
                         "paper_value": val, "relation": rel,
                         "ours_median": med, "ours_p90": s.get("p90"), "ours_mean": s.get("mean"),
                         "median_over_paper": None if med is None else med / val,
                         "p90_within_bound": (None if rel != "<" or s.get("p90") is None else bool(s["p90"] < val))})
    return rows


def is_paper_scene(scene: dict) -> bool:
    """Whether a study's scene is one of the seed paper's (its page then compares with the paper)."""
    return str(scene.get("name", "")).startswith("aparicio2021")


def quality(cols: dict[str, np.ndarray]) -> dict:
    """Per-row quality over the poses: the fraction whose seen LEDs are all in the receiver's linear
    range, the mean number outside it, missed (rendered, not detected) and clipped per realization."""
    if "n_nonlinear" not in cols or np.any(cols["n_nonlinear"] < 0):     # absent, or a mesh hole: unknown
        return {}
    first = cols["algorithm"] == cols["algorithm"][0]          # one row per pose and realization
    return {"linear_all_fraction": float(np.mean(cols["n_nonlinear"][first] == 0)),
            "nonlinear_mean": float(np.mean(cols["n_nonlinear"][first])),
            "missed_mean": float(np.mean(cols["n_missed"][first])),
            "clipped_mean": float(np.mean(cols["n_clipped"][first]))}


def light(cols: dict[str, np.ndarray]) -> dict:
    """The reflected over the direct light at the poses (median and range), where the table has it."""
    if "reflected_over_direct" not in cols:
        return {}
    v = cols["reflected_over_direct"][np.isfinite(cols["reflected_over_direct"])]
    if v.size == 0:
        return {}
    return {"reflected_over_direct_median": float(np.median(v)), "min": float(v.min()), "max": float(v.max())}


def error_budget(cols: dict[str, np.ndarray]) -> dict:
    """Per algorithm (× SNR): the median over poses of the systematic part of the position error (the
    distance of the realizations' mean estimate from the truth, less the mean's own noise s²/n) and
    of its random part (the realizations' standard deviation s about that mean) [cm]; which dominates."""
    out = {}
    for key, _alg, _snr, sel in _groups(cols):
        m = sel & cols["ok"].astype(bool)
        pid = cols["pose_id"][m]
        if pid.size == 0:
            continue
        e = np.c_[cols["err_x_m"][m], cols["err_y_m"][m], cols["err_z_m"][m]] * 100
        u, inv = np.unique(pid, return_inverse=True)
        n = np.bincount(inv).astype(float)
        mean = np.stack([np.bincount(inv, e[:, k]) / n for k in range(3)], 1)
        dev = e - mean[inv]
        several = n >= 2
        var = np.bincount(inv, (dev ** 2).sum(1)) / np.maximum(n - 1, 1)      # s² of the 3-D error, per pose
        # |mean|² over-states the bias by s²/n (the mean's own noise): take that out
        bias2 = np.where(several, np.maximum((mean ** 2).sum(1) - var / n, 0.0), (mean ** 2).sum(1))
        bias, rnd = float(np.median(np.sqrt(bias2))), (float(np.median(np.sqrt(var[several])))
                                                       if several.any() else None)
        out[key] = {"systematic_cm": bias, "random_cm": rnd,
                    "dominant": "systematic" if rnd is None or bias > rnd else "random"}
    return out


def coverage(cols: dict[str, np.ndarray], requirement_m: float) -> dict:
    """Per algorithm (× SNR): the fraction of the poses (every γ) where at least 90 % of the
    realizations give a pose whose position error is within ``requirement_m`` [m]."""
    out = {}
    for key, _alg, _snr, sel in _groups(cols):
        pid = cols["pose_id"][sel]
        good = cols["ok"][sel].astype(bool) & (cols["err_position_m"][sel] <= requirement_m)
        u, inv = np.unique(pid, return_inverse=True)
        frac = np.bincount(inv, good) / np.bincount(inv)
        out[key] = {"requirement_m": requirement_m, "covered_fraction": float(np.mean(frac >= 0.9)),
                    "poses": int(len(u))}
    return out


def conclusions(summary: dict, comparison: list[dict], study: dict, extra: dict | None = None) -> list[str]:
    """Sentences computed from the summary (and, for the paper's scenes, the paper comparison),
    the per-row quality, the light, the error's parts and the coverage (nothing hand-typed)."""
    out = []
    extra = extra or {}
    pos = {k: d["position_cm"].get("median") for k, d in summary.items() if d["position_cm"].get("median") is not None}
    if pos:
        best = min(pos, key=pos.get)
        worst = max(pos, key=pos.get)
        out.append(f"Lowest median 3-D position error: {best.upper()} ({svg.fmt(pos[best])} cm); highest: "
                   f"{worst.upper()} ({svg.fmt(pos[worst])} cm).")
    for k, d in summary.items():
        if d["ok_rate"] < 0.99:
            top = sorted(d["reasons"].items(), key=lambda kv: -kv[1])[:2]
            why = "; ".join(f"{r} ({c})" for r, c in top)
            out.append(f"{k.upper()} gives a pose in {svg.fmt(100 * d['ok_rate'])} % of realizations; most common "
                       f"reasons for none: {why}.")
    by_alg: dict[str, list[dict]] = {}
    for r in comparison:
        by_alg.setdefault(r["algorithm"], []).append(r)
    for alg, rows in by_alg.items():
        ratios = [f"{_SYM[r['quantity']]} {svg.fmt(r['median_over_paper'], 2)}×" for r in rows
                  if r["median_over_paper"] is not None]
        bounds = [r for r in rows if r["p90_within_bound"] is not None]
        met = sum(r["p90_within_bound"] for r in bounds)
        out.append(f"{alg.upper()} against the paper: our median / the paper's figure = {', '.join(ratios)}; "
                   f"{met} of {len(bounds)} of its '<' bounds hold for 90 % of our realizations.")
    # error scaling with the SNR, measured where several noise levels were run
    snr_keys = [k for k in summary if "@" in k]
    algs = dict.fromkeys(k.split("@")[0] for k in snr_keys)
    for alg in algs:
        pts = [(float(k.split("@")[1].removesuffix("dB")), summary[k]["position_cm"].get("median"))
               for k in snr_keys if k.split("@")[0] == alg]
        pts = [(s, m) for s, m in pts if m]
        if len(pts) >= 2:
            s, m = np.array(pts).T
            slope = np.polyfit(s, 20 * np.log10(m), 1)[0]
            out.append(f"{alg.upper()}: the median position error falls by {svg.fmt(-slope, 2)} dB per dB of SNR "
                       f"(1 would be 10^(−SNR/20), the linear regime), from {svg.fmt(m[0])} cm at "
                       f"{svg.fmt(s[0])} dB to {svg.fmt(m[-1])} cm at {svg.fmt(s[-1])} dB.")
    noise = study.get("noise", {})
    if noise.get("mode") == "snr" and comparison:
        worse = [r for r in comparison if r["median_over_paper"] and r["median_over_paper"] > 1.5]
        if worse:
            out.append(f"Against the paper: {len(worse)} of {len(comparison)} of its figures are more than 1.5× ours "
                       "apart at this SNR. That compares SNR definitions as much as receivers: the paper does not "
                       "define its SNR, qadasim's (the power of the noise-free, band-passed V_sum over the noise "
                       "power in the pass band) is one of several, and none of five definitions "
                       "(signal.noise.snr_reference) reproduces the paper's figures (qadasim reproduce aparicio2021).")
    q = extra.get("quality") or {}
    if q:
        out.append(f"At {svg.fmt(100 * q['linear_all_fraction'], 3)} % of the poses every LED seen is in the receiver's "
                   f"linear range; on average {svg.fmt(q['nonlinear_mean'], 2)} LED(s) per pose are outside it (the "
                   "spot saturates a quadrant pair or the diode's edge cuts it), "
                   f"{svg.fmt(q['missed_mean'], 2)} rendered but missed and {svg.fmt(q['clipped_mean'], 2)} lost to "
                   "ADC clipping per realization.")
    lt = extra.get("light") or {}
    room = extra.get("room")
    if lt and lt["max"] > 0:
        out.append(f"Reflected light on the receiver is {svg.fmt(lt['reflected_over_direct_median'], 3)}× its direct "
                   f"light (median over the poses; {svg.fmt(lt['min'], 3)} … {svg.fmt(lt['max'], 3)}).")
    elif room:
        out.append("The scene has a room, but this study's engine renders the line of sight only: its reflected "
                   "light is not in these numbers ([engine] name = \"auto\", \"hybrid\" or \"raytrace\").")
    for key, d in (extra.get("budget") or {}).items():
        if d["random_cm"] is not None:
            out.append(f"{key.upper()}: the {d['dominant']} part dominates the position error (median over poses: "
                       f"systematic {svg.fmt(d['systematic_cm'], 3)} cm, random {svg.fmt(d['random_cm'], 3)} cm).")
    for key, d in (extra.get("coverage") or {}).items():
        out.append(f"{key.upper()}: {svg.fmt(100 * d['covered_fraction'], 3)} % of the {d['poses']} poses meet the "
                   f"requirement (90 % of realizations within {svg.fmt(100 * d['requirement_m'], 3)} cm).")
    if study.get("inverse", "eq3") == "eq3":
        out.append("Image points by eq. (3) with the scene's calibration; eq. (3) at the nominal l ignores the "
                   "dead gap (p = 2·spot/(l − g)), a bias at any SNR that the study option inverse = \"exact\" "
                   "removes.")
    return out


def _maps(cols, sel, xs, ys) -> dict[str, np.ndarray]:
    xi = np.searchsorted(xs, np.round(cols["x_true_m"][sel], 9))
    yi = np.searchsorted(ys, np.round(cols["y_true_m"][sel], 9))
    n = np.zeros((len(ys), len(xs)))
    np.add.at(n, (yi, xi), 1)
    out = {}
    for q, col, scale, _unit in QUANTITIES:
        s = np.zeros((len(ys), len(xs)))
        np.add.at(s, (yi, xi), np.abs(cols[col][sel]) * scale)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[q] = s / n
    return out


def _room_text(scene: dict, furniture: list[dict]) -> str:
    room = scene.get("room")
    if room is None:
        return "free space"
    if room.get("kind") != "box":
        return f"Mitsuba scene {room.get('xml')}"
    m = room.get("materials", {})
    mat = lambda k: f"{k} {m.get(k, {}).get('bsdf')} ρ {svg.fmt(m.get(k, {}).get('reflectance'))}"
    out = (f"box {' × '.join(svg.fmt(v) for v in room.get('size', []))} m; {mat('walls')}, {mat('ceiling')}, "
           f"{mat('floor')}")
    if furniture:
        out += "; furniture: " + "; ".join(f"{f['file']} [{', '.join(svg.fmt(v, 3) for v in f['lo'])}] … "
                                           f"[{', '.join(svg.fmt(v, 3) for v in f['hi'])}] m" for f in furniture)
    return out


def _noise_text(study: dict, scene: dict) -> str:
    noise = study.get("noise", {})
    sn = scene.get("signal", {}).get("noise", {})
    mode = noise.get("mode", sn.get("mode"))
    if mode == "snr":
        ref = noise.get("snr_reference") or sn.get("snr_reference", "sum")
        return f"target SNR {noise.get('snr_db')} dB, measured on {ref} ({_snr_definition(ref)})"
    if mode == "physical":
        return (f"physical: shot noise of each quadrant's current, ambient {svg.fmt(sn.get('ambient'))} W/m² on the "
                f"aperture plane, feedback-resistor thermal noise at {svg.fmt(sn.get('temperature'))} K, amplifier "
                f"noise {svg.fmt(sn.get('amp_current_noise'))} A/√Hz and {svg.fmt(sn.get('amp_voltage_noise'))} V/√Hz, "
                f"diode capacitance {svg.fmt(1e12 * (sn.get('diode_capacitance') or 0.0))} pF")
    return "none (the signal chain digitises the noise-free records)"


def _settings(study: dict, scene: dict, meta: dict, n_rows: int) -> list[tuple[str, object]]:
    poses = study.get("poses", {})
    grid = poses.get("grid")
    rc = scene.get("receiver", {})
    ap, dio = rc.get("aperture", {}), rc.get("diode", {})
    cal = scene.get("calibration", {})
    eng = study.get("engine") or {}
    furniture = json.loads(meta.get("furniture") or "[]")
    size = ap.get("side") if "side" in ap else ap.get("diameter")
    rows = [("study", f"{study.get('name')}: {study.get('description', '')}"),
            ("scene", f"{scene.get('name')}: {scene.get('description', '')}"),
            ("room", _room_text(scene, furniture)),
            ("room model (room-aware estimation)", study.get("room_model") or "none: PnP on eq. (3)'s image points"),
            ("receiver", f"{rc.get('type')}: {ap.get('shape', 'square')} hole "
             f"{'l' if 'side' in ap else 'd'} = {svg.fmt(1e3 * (size or float('nan')), 4)} mm, "
             f"h_ap = {svg.fmt(1e3 * ap.get('height', float('nan')), 4)} mm, thickness "
             f"{svg.fmt(1e3 * ap.get('thickness', 0.0), 3)} mm; diode Ø {svg.fmt(1e3 * dio.get('diameter', float('nan')), 3)} mm, "
             f"gap {svg.fmt(1e6 * dio.get('gap', float('nan')), 3)} µm"),
            ("calibration (eq. 3)", f"λ = {svg.fmt(cal.get('focal_scale'), 5)}, δ = {svg.fmt(cal.get('skew'), 4)} rad, "
             f"centre = ({', '.join(svg.fmt(1e3 * c, 4) for c in cal.get('center', [0, 0]))}) mm, "
             f"l = {svg.fmt(1e3 * cal.get('side', float('nan')), 4)} mm, h = {svg.fmt(1e3 * cal.get('height', float('nan')), 4)} mm"
             + (f" ({', '.join(cal['derived'])} from the aperture)" if cal.get("derived") else "")),
            ("poses", (f"grid x ∈ [{', '.join(svg.fmt(v) for v in grid['x_m'])}] m, y ∈ [{', '.join(svg.fmt(v) for v in grid['y_m'])}] m, "
                       f"step {svg.fmt(grid['step_m'])} m, receiver height z = {svg.fmt(grid['z_m'])} m") if grid
             else f"{len(poses.get('points_m') or [])} points: {poses.get('points_m')}"),
            ("orientations α, β, γ [deg]", f"{poses.get('alpha_deg')}, {poses.get('beta_deg')}, {poses.get('gamma_deg')}"),
            ("noise", _noise_text(study, scene)
             + (f"; ratio rule {study['noise']['ratio_rule']}" if study.get("noise", {}).get("ratio_rule") else "")),
            ("realizations", study.get("realizations")), ("algorithms", ", ".join(study.get("algorithms", []))),
            ("inverse (ratios → image points)", study.get("inverse")),
            ("engine", ", ".join(f"{k} = {v}" for k, v in eng.items() if v is not None) or "analytic"),
            ("perturbations", json.dumps(study.get("perturbations")) if study.get("perturbations") else "none"),
            ("coverage requirement", f"{svg.fmt(100 * study['requirement_m'], 3)} cm" if study.get("requirement_m")
             else "none (qadasim report DIR --requirement 10cm)"),
            ("seed", meta.get("seed")), ("chunk poses", study.get("chunk_poses")), ("table rows", n_rows),
            ("results written by", f"qadasim {meta.get('qadasim_version')}"),
            ("study fingerprint", meta.get("fingerprint")),
            ("run time of the last run [s]", _float(meta.get("elapsed_s_last_run")))]
    return rows


def _snr_definition(ref: str) -> str:
    """What the SNR is measured on (``signal.noise.snr_reference``; qadasim.signal.noise)."""
    if ref == "sum":
        return ("P_s / P_n per pose: P_s the mean power of the noise-free, band-passed V_sum (all LEDs, "
                "pass band only), P_n the noise variance added to V_sum, all in the pass band (qadasim.signal.noise)")
    return f"snr_reference = {ref!r} (qadasim.signal.noise; 'paper' is 'measured', MATLAB awgn 'measured')"


def _front_end(summ: dict) -> list[tuple[str, object]]:
    fe = next((d["front_end"] for d in summ.values() if "front_end" in d), None)
    if fe is None:
        return []
    return [("front end", f"R_f = {svg.fmt(fe['gain_v_per_a'], 4)} V/A, difference gain {svg.fmt(fe['difference_gain'], 3)} "
             f"(signal.gain), ADC utilisation ≤ {svg.fmt(fe['adc_utilisation_max'], 3)} of FS/2, "
             f"{svg.fmt(100 * fe['clipped_rate'], 3)} % of realizations clipped")]


def _quality_tables(cols, extra: dict) -> list[Table]:
    """The error's parts and the per-row quality as tables."""
    out = []
    budget = extra.get("budget") or {}
    if budget:
        out.append(Table(["algorithm", "systematic [cm]", "random [cm]", "dominant"],
                         [[k.upper(), d["systematic_cm"], d["random_cm"], d["dominant"]] for k, d in budget.items()],
                         "The position error's parts (median over poses): the distance of the mean estimate "
                         "from the truth, and the realizations' RMS spread about it", digits=3))
    cov = extra.get("coverage") or {}
    if cov:
        out.append(Table(["algorithm", "requirement [cm]", "poses meeting it [%]"],
                         [[k.upper(), 100 * d["requirement_m"], 100 * d["covered_fraction"]] for k, d in cov.items()],
                         "Coverage: poses where 90 % of the realizations are within the requirement", digits=3))
    q = extra.get("quality") or {}
    if q:
        out.append(Table(["poses with every LED in the linear range [%]", "LEDs outside it per pose",
                          "LEDs missed per realization", "LEDs clipped per realization"],
                         [[100 * q["linear_all_fraction"], q["nonlinear_mean"], q["missed_mean"], q["clipped_mean"]]],
                         "Per-row quality (the table's n_nonlinear, n_missed, n_clipped)", digits=3))
    return out


def _float(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return v


def _overlay(scene: dict, meta: dict) -> svg.Overlay:
    """LEDs, room walls and furniture footprints for the floor maps."""
    room = scene.get("room")
    outline = None
    if room is not None and room.get("kind") == "box":
        (w, d), (cx, cy) = room["size"][:2], room.get("center", [0.0, 0.0])
        outline = (cx - w / 2, cy - d / 2, cx + w / 2, cy + d / 2)
    boxes = tuple((f["lo"][0], f["lo"][1], f["hi"][0], f["hi"][1], f["file"])
                  for f in json.loads(meta.get("furniture") or "[]"))
    return svg.Overlay(points=tuple((l["position"][0], l["position"][1], l["id"]) for l in scene.get("leds", [])),
                       boxes=boxes, outline=outline)


def _cell_index(cols, sel, xs, ys) -> tuple[np.ndarray, np.ndarray]:
    return (np.searchsorted(ys, np.round(cols["y_true_m"][sel], 9)), np.searchsorted(xs, np.round(cols["x_true_m"][sel], 9)))


def _cell_mean(cols, sel, values, xs, ys) -> np.ndarray:
    """Mean of ``values`` (for the rows ``sel``) per grid cell (NaN: no row)."""
    yi, xi = _cell_index(cols, sel, xs, ys)
    n, acc = np.zeros((len(ys), len(xs))), np.zeros((len(ys), len(xs)))
    np.add.at(n, (yi, xi), 1)
    np.add.at(acc, (yi, xi), values)
    with np.errstate(invalid="ignore", divide="ignore"):
        return acc / n


def _quality_maps(cols, groups, map_gammas, xs, ys, requirement_m, overlay) -> list[tuple[str, str, str]]:
    """(file, svg, caption) of the maps of where the receiver works: the fraction of its LEDs in
    the linear range and, with a requirement, where 90 % of realizations meet it."""
    out = []
    gsel = {g: np.isclose(cols["gamma_true_deg"], g) for g in map_gammas}
    first = cols["algorithm"] == cols["algorithm"][0]
    if "n_nonlinear" in cols and not np.any(cols["n_nonlinear"] < 0):
        n = cols["n_nonlinear"].astype(float)
        panels = [[(f"γ = {g:g}°", xs, ys, _cell_mean(cols, first & gsel[g], n[first & gsel[g]], xs, ys))
                   for g in map_gammas]]
        top = max(float(np.max(n)), 1.0)
        out.append(("map_linear.svg", svg.heatmap_grid(panels, svg.Scale(0.0, top), "LEDs",
                                                        "LEDs seen outside the receiver's linear range (0: none; grey: "
                                                        "no pose)", overlay=overlay,
                                                        ticks={float(k): str(k) for k in range(int(top) + 1)}),
                    "How many of the LEDs seen at each pose have their spot outside the receiver's linear range "
                    "(off the diode's edge or past a dead gap): their ratios saturate and eq. (3) no longer holds "
                    "for them. LEDs, walls and furniture drawn on."))
    if requirement_m:
        good = (cols["ok"].astype(bool) & (cols["err_position_m"] <= requirement_m)).astype(float)
        panels = [[(f"{key.upper()}, γ = {g:g}°", xs, ys,
                    (_cell_mean(cols, sel & gsel[g], good[sel & gsel[g]], xs, ys) >= 0.9).astype(float)
                    + np.where(np.isnan(_cell_mean(cols, sel & gsel[g], good[sel & gsel[g]], xs, ys)), np.nan, 0.0))
                   for g in map_gammas] for key, _a, _s, sel in groups]
        out.append(("map_coverage.svg", svg.heatmap_grid(panels, svg.Scale(0.0, 1.0), "meets it",
                                                          f"where 90 % of realizations are within "
                                                          f"{svg.fmt(100 * requirement_m, 3)} cm",
                                                          overlay=overlay, ticks={0.0: "no", 1.0: "yes"}),
                    f"Coverage: the poses where at least 90 % of the realizations give a position within "
                    f"{svg.fmt(100 * requirement_m, 3)} cm (yellow), for every algorithm and orientation."))
    return out


def write_report(out: Path, gamma_map: float | None = None, requirement_m: float | None = None,
                 paper: bool | None = None) -> list[Path]:
    """Write the report for a finished study directory; returns the files written.

    ``gamma_map`` restricts the heatmaps to one orientation [deg] (default: every γ of the study);
    a γ the study does not have raises :class:`~qadasim.errors.StudyError`. ``requirement_m``: the
    coverage requirement on the position error [m] (default: the study's ``requirement_m``);
    ``paper``: compare with the seed paper's figures (default: for the paper's scenes only)."""
    out = Path(out)
    cols, meta = load_columns(out)
    rep = out / "report"
    rep.mkdir(exist_ok=True)
    summ = summarize(cols)
    study = json.loads(meta.get("study", "{}"))
    scene = json.loads(meta.get("scene", "{}"))
    paper = is_paper_scene(scene) if paper is None else paper
    comp = paper_comparison(summ) if paper else []
    if requirement_m is None:
        requirement_m = study.get("requirement_m")
    if requirement_m is not None:
        study = dict(study, requirement_m=requirement_m)
    extra = {"quality": quality(cols), "light": light(cols), "budget": error_budget(cols), "room": scene.get("room"),
             "coverage": coverage(cols, requirement_m) if requirement_m else {}}
    overlay = _overlay(scene, meta)
    gammas = np.unique(np.round(cols["gamma_true_deg"], 6))
    if gamma_map is not None:
        if not np.any(np.isclose(gammas, gamma_map)):
            raise StudyError(f"--gamma-deg {gamma_map:g}: the study has γ = {', '.join(f'{g:g}' for g in gammas)} only")
        map_gammas = [float(gammas[np.isclose(gammas, gamma_map)][0])]
    else:
        map_gammas = [float(g) for g in gammas]
    is_grid = bool(study.get("poses", {}).get("grid"))
    groups = _groups(cols)
    files: list[Path] = []
    figs: list[Figure] = []
    ok = cols["ok"].astype(bool)

    if is_grid:   # heatmaps: one figure per quantity, rows = algorithm (× SNR), columns = γ, one scale
        xs = np.unique(np.round(cols["x_true_m"], 9))
        ys = np.unique(np.round(cols["y_true_m"], 9))
        maps = {(key, g): _maps(cols, sel & ok & np.isclose(cols["gamma_true_deg"], g), xs, ys)
                for key, _a, _s, sel in groups for g in map_gammas}
        for q, _col, _scale, unit in QUANTITIES:
            allv = np.concatenate([m[q].ravel() for m in maps.values()])
            sc = svg.Scale.of(allv, clip_percentile=99)
            panels = [[(f"{key.upper()}, γ = {g:g}°", xs, ys, maps[(key, g)][q]) for g in map_gammas]
                      for key, _a, _s, _sel in groups]
            name = f"heatmap_{q}.svg"
            (rep / name).write_text(svg.heatmap_grid(
                panels, sc, f"|{_SYM[q]}| [{unit}]",
                f"mean absolute {_SYM[q]} error over the floor [{unit}] (one colour scale; top clipped at the 99th percentile)",
                overlay=overlay))
            files.append(rep / name)
            figs.append(Figure(name, f"Mean absolute {_SYM[q]} error over the floor grid [{unit}] for every algorithm "
                                     f"(rows) and orientation (columns), on one colour scale"
                                     f"{' (Figs. 3–5)' if paper else ''}, the LEDs, walls and furniture drawn on. "
                                     "Hover a cell for its value; grey: no pose."))
        cover_figs = []
        for name, text, caption in _quality_maps(cols, groups, map_gammas, xs, ys, requirement_m, overlay):
            (rep / name).write_text(text)
            files.append(rep / name)
            cover_figs.append(Figure(name, caption))
    # CDFs: per algorithm (× SNR); x ranges shared across algorithms so panels compare
    if is_grid or len(gammas) <= 4:
        sub = {f"γ = {g:g}°": np.isclose(cols["gamma_true_deg"], g) for g in gammas}
    else:   # explicit points swept in γ: one curve per point (Figs. 7–9)
        pts = np.unique(np.round(np.c_[cols["x_true_m"], cols["y_true_m"]], 6), axis=0)
        sub = {f"({p[0]:g}, {p[1]:g}) m": np.isclose(cols["x_true_m"], p[0]) & np.isclose(cols["y_true_m"], p[1])
               for p in pts}
    xmax = {}
    for q, col, scale, _unit in QUANTITIES:
        v = np.abs(cols[col][ok]) * scale
        v = v[np.isfinite(v)]
        hi = float(np.percentile(v, 97.5)) if v.size else 1.0
        ref = max((PAPER[a][q][1] for a in PAPER), default=0.0)
        xmax[q] = max(hi, min(1.3 * ref, 3 * hi), 1e-12)
    cdf_figs = []
    for key, alg, _snr, sel in groups:
        panels = []
        for q, col, scale, unit in QUANTITIES:
            p = {"title": f"|{_SYM[q]}|", "xlabel": f"absolute error {_SYM[q]} [{unit}]", "xmax": xmax[q],
                 "curves": {name: np.abs(cols[col][sel & ok & m]) * scale for name, m in sub.items()},
                 "lines": [], "bands": []}
            if paper and alg in PAPER:
                rel, val = PAPER[alg][q]
                p["lines"].append((val, f"paper {rel} {val:g}"))
                if rel == "<":
                    p["bands"].append((0.0, val, f"paper: {_SYM[q]} errors below {val:g} {unit}"))
            panels.append(p)
        name = f"cdf_{key.replace('@', '_')}.svg"
        (rep / name).write_text(svg.cdf_panels(panels, f"{key.upper()}: CDF of the absolute errors"))
        files.append(rep / name)
        cdf_figs.append(Figure(name, f"{key.upper()}: CDFs of the absolute errors" + (
            " (Figs. 6–10), the paper's §5 figures dashed ('<': a bound, shaded below; '≈': a level)." if paper else ".")))

    doc = {"study": study.get("name"), "qadasim_version": meta.get("qadasim_version"), "seed": meta.get("seed"),
           "rows": int(len(cols["ok"])), "summary": summ, "paper_comparison": comp, **extra}
    doc.pop("room")
    (rep / "summary.json").write_text(json.dumps(doc, indent=2))

    qcols = [f"{_SYM[q]} [{u}]" for q, _c, _s, u in QUANTITIES]
    med = Table(["algorithm", "rows", "ok [%]", *qcols, "3-D position [cm]"],
                [[k.upper(), d["rows"], 100 * d["ok_rate"], *(d[f"{q}_{u}"].get("median") for q, _c, _s, u in QUANTITIES),
                  d["position_cm"].get("median")] for k, d in summ.items()],
                "Median absolute errors", digits=3)
    p90 = Table(["algorithm", *qcols, "3-D position [cm]"],
                [[k.upper(), *(d[f"{q}_{u}"].get("p90") for q, _c, _s, u in QUANTITIES), d["position_cm"].get("p90")]
                 for k, d in summ.items()], "90th percentiles of the absolute errors", digits=3)
    mean = Table(["algorithm", *qcols],
                 [[k.upper(), *(f"{svg.fmt(d[f'{q}_{u}'].get('mean'))} ± {svg.fmt(d[f'{q}_{u}'].get('mean_stderr'), 2)}"
                                for q, _c, _s, u in QUANTITIES)] for k, d in summ.items()],
                 "Mean absolute errors ± standard error of the mean")
    cmp_t = Table(["algorithm", "quantity", "unit", "paper", "ours: median", "ours: p90", "ours: mean",
                   "median / paper", "p90 below the bound"],
                  [[r["algorithm"].upper(), _SYM[r["quantity"]], r["unit"], r["paper"], r["ours_median"], r["ours_p90"],
                    r["ours_mean"], r["median_over_paper"], r["p90_within_bound"]] for r in comp],
                  "The paper's §5 figures ('<' a bound, '≈' a level, read off its CDFs) against ours", digits=3)
    leds = Table(["LED", "x [m]", "y [m]", "z [m]", "power [W]", "pattern", "code"],
                 [[l["id"], *l["position"], l.get("power"), l.get("pattern", {}).get("type"), l.get("code")]
                  for l in scene.get("leds", [])], "LEDs of the scene")
    rel = lambda p: Path("..") / p
    links = [("results.parquet (the full table)", str(rel("results.parquet"))), ("study.json (manifest)", str(rel("study.json"))),
             ("summary.json", "summary.json"), ("summary.md", "summary.md")] + [(f.name, f.name) for f in files]
    page = Page(title=f"Study {study.get('name')}", subtitle=study.get("description", ""),
                settings=_settings(study, scene, meta, int(len(cols["ok"]))) + _front_end(summ),
                conclusions=conclusions(summ, comp, study, extra),
                sections=[Section("Errors", tables=[med, p90, mean, *_quality_tables(cols, extra)]),
                          Section("Against the paper", tables=[cmp_t]) if paper else None,
                          Section("Error maps over the floor", figures=figs) if figs else None,
                          Section("Where the receiver works", figures=cover_figs) if is_grid and cover_figs else None,
                          Section("Error distributions", figures=cdf_figs),
                          Section("Scene", tables=[leds]),
                          Section("Study file", code=meta.get("study_toml") or json.dumps(study, indent=2))],
                links=links)
    page.sections = [s for s in page.sections if s is not None]
    files = write_page(page, rep / "index.html", rep / "summary.md") + [rep / "summary.json"] + files
    return files
