"""The experiment-twin page: each hypothesis's fitted calibration and Table 2 beside the paper's
(``twin.md``, ``twin.json``), read from the typed :class:`~qadasim.analysis.twin.TwinResult`."""
from __future__ import annotations

import json
from pathlib import Path

from ..analysis.twin import PLACEMENTS, TwinResult
from ..study.reproduce.paper import PAPER_CALIBRATION, TABLE2, TABLE2_POINTS_TEXT

__all__ = ["write_twin", "twin_markdown"]

_Q = ("x", "y", "z", "alpha", "beta", "gamma")


def _f(v, fmt=".2f") -> str:
    return "–" if v is None else format(v, fmt)


def twin_markdown(res: TwinResult) -> str:
    o = res.options
    pc = PAPER_CALIBRATION
    L = ["# Experiment twin (seed paper §6, Table 2)", "",
         f"IPPE ({o.algorithm}), γ ∈ {{{', '.join(f'{g:g}' for g in o.gammas_deg)}}}°, {o.realizations} "
         f"realizations per point, errors beyond {o.outlier_sigmas:g}σ of their group dropped; physical noise with "
         f"{o.ambient_w_m2:g} W/m² ambient on the aperture; multipath "
         + ("converged over every order (ray tracer, bounces = 'all')" if o.bounces == "all" else
            f"traced to {o.bounces} orders{' plus the geometric tail' if o.tail else ''}")
         + f"; eq. (3) fitted on a {o.calibration_step_m:g} m floor "
         f"grid × γ ∈ {{{', '.join(f'{g:g}' for g in o.calibration_gammas)}}}° by the paper's objective (PnP "
         f"position error) from the closed form. {TABLE2_POINTS_TEXT}.", "",
         "Placements of the three points [m]: " + "; ".join(f"{k}: {', '.join(f'({x:g}, {y:g})' for x, y in v)}"
                                                           for k, v in PLACEMENTS.items()), "",
         "## Fitted calibration", "",
         "λ and the centre by the paper's objective (PnP position error; the closed-form fit in brackets); δ by "
         "the closed form only, because the position objective is flat in δ (its RMS at δ ± 0.1 rad, and the "
         "yaw it moves, in the last columns).", "",
         "| case | λ | δ [rad] | c_x [mm] | c_y [mm] | position RMS [cm] | RMS at δ ± 0.1 [cm] | yaw shift at δ + 0.1 [deg] |",
         "|---|---|---|---|---|---|---|---|",
         f"| **paper** | {pc['focal_scale']} | {pc['skew_rad']} | {pc['center_mm'][0]} | {pc['center_mm'][1]} | – | – | – |"]
    for c in res.cases:
        p, k, fl = c.calibration_paper_objective, c.calibration_closed_form, c.skew_flatness
        pc_mm, kc_mm = [1e3 * v for v in p.center_m], [1e3 * v for v in k.center_m]
        L.append(f"| {c.case} | {p.focal_scale:.4f} ± {p.focal_scale_stderr:.4f} ({k.focal_scale:.4f}) | "
                 f"{k.skew_rad:+.4f} ± {k.skew_rad_stderr:.4f} | {pc_mm[0]:+.4f} "
                 f"({kc_mm[0]:+.4f}) | {pc_mm[1]:+.4f} ({kc_mm[1]:+.4f}) | "
                 f"{100 * p.residual_rms_m:.2f} | {100 * fl['rms_m_skew_minus']:.2f} / {100 * fl['rms_m_skew_plus']:.2f} | "
                 f"{fl['yaw_shift_deg_skew_plus']:+.2f} |")
    for stat in ("mean", "median", "std"):
        L += ["", f"## Table 2, 'Total' row: {stat} of the absolute error (cm, deg), placement A", "",
              "| case | " + " | ".join(_Q) + " | ok % |", "|---|" + "---|" * 7,
              "| **paper** | " + " | ".join(f"{TABLE2[stat][q]:.2f}" for q in _Q) + " | – |"]
        for c in res.cases:
            t = c.table2["A"]
            L.append(f"| {c.case} | " + " | ".join(_f(getattr(getattr(t.table.total, q), stat)) for q in _Q)
                     + f" | {100 * t.ok_rate:.1f} |")
    L += ["", "## Sensitivity to where the points are: mean absolute error, 'Total' row (cm, deg)", "",
          "| case | placement | " + " | ".join(_Q) + " |", "|---|---|" + "---|" * 6]
    for c in res.cases:
        for pl, t in c.table2.items():
            L.append(f"| {c.case} | {pl} | " + " | ".join(_f(getattr(t.table.total, q).mean) for q in _Q) + " |")
    L += ["", "## With the paper's published calibration instead of the fitted one (placement A, mean)", "",
          "| case | " + " | ".join(_Q) + " |", "|---|" + "---|" * 6]
    for c in res.cases:
        t = c.table2_with_paper_calibration["A"]
        L.append(f"| {c.case} | " + " | ".join(_f(getattr(t.table.total, q).mean) for q in _Q) + " |")
    L += ["", "## Reflected light at the evaluation poses", "",
          "| case | reflected / direct | p scale κ median (range) | tail share of the reflected power |",
          "|---|---|---|---|"]
    for c in res.cases:
        m = c.multipath
        if m:
            L.append(f"| {c.case} | {m.reflected_over_direct_mean:.3f} | {m.kappa_median:.3f} "
                     f"({m.kappa_range[0]:.3f}–{m.kappa_range[1]:.3f}) | {_f(m.tail_share_of_reflected, '.3f')} |")
    L += ["", f"Run time {res.time_s:.0f} s.", ""]
    return "\n".join(L)


def write_twin(res: TwinResult, out_dir) -> list[Path]:
    """twin.md and twin.json into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "twin.md").write_text(twin_markdown(res))
    (out / "twin.json").write_text(json.dumps(res.to_json(), indent=1, allow_nan=False) + "\n")
    return [out / "twin.md", out / "twin.json"]
