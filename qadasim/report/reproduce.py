"""The paper-reproduction page: the paper's numbers beside ours under each SNR reference, the
qualitative statements checked, and the figures (Figs. 3–10). Self-contained: ``reproduce.md``
(Markdown with the PNGs beside it), ``index.html`` (images embedded) and ``reproduce.json``."""
from __future__ import annotations

import base64
import html
import json
from pathlib import Path

from ..study.reproduce import CLAIMS, MATCH, ReproduceResult, resolve_reference
from ..plots import reproduce as pr
from ..version import __version__

__all__ = ["write_reproduce", "reproduce_markdown"]

#: one sentence per reference (the same as qadasim.signal.noise's docstring)
_DEFS = {
    "sum": "qadasim's definition: in-band AC power of the noise-free V_sum of all LEDs over the power of the "
           "noise added to V_sum, white over the pass band; V_lr, V_bt get independent noise of that power.",
    "measured": "MATLAB awgn(x, snr, 'measured') on each acquired signal: V_sum, V_lr and V_bt each get "
                "independent noise, white over (0, f_s/2), of power (its own mean square) / SNR.",
    "quadrant": "each quadrant's TIA output gets independent noise, white over the pass band, of power (its own "
                "in-band AC power) / SNR, before the sums.",
    "led": "as sum, with the signal power of one LED (the mean over the LEDs of each LED's part of V_sum).",
    "matched": "the SNR at the matched filter's output: mean over the LEDs of the squared noise-free peak of "
               "each LED alone, over the variance of the filter's output noise.",
}
_ALGS = ("ippe", "rpnp", "epnp")


def _f(v, fmt=".3g") -> str:
    return "–" if v is None else format(v, fmt)


def _label(ref: str) -> str:
    return f"paper preset ({resolve_reference(ref)})" if ref == "paper" else ref


def _figures(res: ReproduceResult, out: Path, all_figures: bool = True) -> list[tuple[str, Path]]:
    figs = []
    refs = list(res.stats)
    # ratios of every stated figure, all references
    labels = [f"{c.algorithm} {c.quantity} {c.relation}{c.value:g} ({'F10' if c.study == 'fig10' else 'F6'})"
              for c in CLAIMS]
    ratios = {_label(r): [row.ratio for row in res.claims if row.reference == r] for r in refs}
    figs.append(("ratios", lambda: pr.ratio_chart(labels, ratios, MATCH, "Stated figures: ours / paper at 10 dB "
                                                                         "(p90 for bounds, median for levels)")))
    for ref in refs[:2] if all_figures else []:
        cv = res.curves[ref]
        for alg in _ALGS:
            m = cv["fig3-6"].maps.get(alg)
            if m is not None:
                figs.append((f"{ref}_fig3-5_{alg}", lambda m=m, alg=alg, ref=ref: pr.map_panels(
                    m, f"Figs. 3–5, {alg.upper()}: mean absolute error, γ = 120° — {_label(ref)}")))
        for alg in _ALGS:
            marks = {c.quantity: [(c.value, 0.9 if c.statistic == "p90" else 0.5, f"paper {c.relation}{c.value:g}")]
                     for c in CLAIMS if c.study == "fig3-6" and c.algorithm == alg}
            figs.append((f"{ref}_fig6_{alg}", lambda cv=cv, alg=alg, marks=marks, ref=ref: pr.cdf_panels(
                cv["fig3-6"].quantiles, cv["fig3-6"].cdf[alg], marks,
                f"Fig. 6, {alg.upper()}: CDF of the absolute errors — {_label(ref)}")))
            figs.append((f"{ref}_fig7-9_{alg}", lambda cv=cv, alg=alg, ref=ref: pr.cdf_panels(
                cv["fig7-9"].quantiles, cv["fig7-9"].cdf[alg], None,
                f"Figs. 7–9, {alg.upper()}: Table 1 points — {_label(ref)}")))
        marks = {c.quantity: [(c.value, 0.9, f"paper IPPE <{c.value:g} (90 %)")] for c in CLAIMS if c.study == "fig10"}
        groups = {alg: cv["fig10"].cdf[alg]["all γ"] for alg in _ALGS if alg in cv["fig10"].cdf}
        figs.append((f"{ref}_fig10", lambda cv=cv, groups=groups, marks=marks, ref=ref: pr.cdf_panels(
            cv["fig10"].quantiles, groups, marks, f"Fig. 10: LED L1 known to σ = 1 cm — {_label(ref)}")))
    written = []
    for name, make in figs:       # one figure open at a time
        fig = make()
        p = out / f"{name}.png"
        fig.savefig(p, dpi=90)
        pr.close(fig)
        written.append((name, p))
    return written


def reproduce_markdown(res: ReproduceResult, figures: list[tuple[str, Path]] | None = None) -> str:
    refs = list(res.stats)
    o = res.options
    L = ["# The seed paper's simulations, reproduced (Aparicio-Esteve et al., Sensors 2021, §5)", "",
         f"qadasim {__version__}; scene `aparicio2021` (free space, analytic engine); SNR {o.snr_db:g} dB; "
         f"{o.realizations} realizations per pose; bundled studies `paper-fig3-6`, `paper-fig7-9`, `paper-fig10`; "
         f"command `qadasim reproduce aparicio2021 --out DIR --references {','.join(refs)}`.", "",
         "The paper adds Gaussian noise 'in order to have a SNR of 10 dB' without saying on what it measures the SNR. "
         "Each reference below is one reading (`signal.noise.snr_reference`, `qadasim.signal.noise`):", ""]
    for r in refs:
        rr = resolve_reference(r)
        eq = res.equivalent_snr_db.get(r)
        mean, lo, hi = (None, None, None) if eq is None else (eq.mean, eq.min, eq.max)
        L.append(f"- **{_label(r)}**: {_DEFS[rr]} 10 dB here is {_f(mean, '.1f')} dB "
                 f"({_f(lo, '.1f')}–{_f(hi, '.1f')} over the Table 1 points) in qadasim's "
                 f"definition.")
    L += ["", "How a stated figure is compared (fixed before any run): a bound ('below 10 cm') with the 90th "
          "percentile of the absolute error, a level ('z is 3 cm') with the median, over every pose, orientation "
          f"and realization of the figure's campaign; it *matches* when ours / paper is within {MATCH:g}×. The "
          "paper's EPnP figures come from an EPnP without a planar branch; qadasim's has one, so they are "
          "counted apart.", "", "## Verdict", "",
          "| reference | matched (all) | matched (IPPE, RPnP) | ours / paper, IPPE and RPnP | ok rate Figs. 3–6 (ippe) |",
          "|---|---|---|---|---|"]
    for r in refs:
        v = res.verdict[r]
        lo, hi = v.ratio_range_without_epnp
        L.append(f"| {_label(r)} | {v.matched} / {v.of} | {v.matched_without_epnp} / {v.of_without_epnp} | "
                 f"{_f(lo, '.2f')} – {_f(hi, '.2f')} | {100 * res.stats[r]['fig3-6']['ippe'].ok_rate:.1f} % |")
    L += ["", "## Every stated figure (cm, deg)", "",
          "| figure | algorithm | quantity | paper | statistic | " + " | ".join(_label(r) for r in refs) + " |",
          "|---|---|---|---|---|" + "---|" * len(refs)]
    for c in CLAIMS:
        cells = []
        for r in refs:
            row = next(x for x in res.claims if x.reference == r and x.claim == c)
            cells.append(f"{_f(row.ours)} ({_f(row.ratio, '.2f')}×){' ✓' if row.match else ''}")
        L.append(f"| {c.figure} | {c.algorithm} | {c.quantity} | {c.relation} {c.value:g} {c.unit} | {c.statistic} | "
                 + " | ".join(cells) + " |")
    L += ["", "## The paper's qualitative statements", "", "| statement | " + " | ".join(_label(r) for r in refs) + " |",
          "|---|" + "---|" * len(refs)]
    for key in ("corners", "points", "similar", "ippe_best"):
        cells = []
        for r in refs:
            q = getattr(res.qualitative[r], key)
            if key in ("corners", "points"):
                det = ", ".join(f"{a} {_f(v.ratio, '.2f')}×" for a, v in q.by_algorithm.items())
            elif key == "similar":
                det = ", ".join(f"{a} {v:.2f}×" for a, v in q.median_ratio_fig79_over_fig6.items())
            else:
                det = "best at " + ", ".join(f"{p}: {a}" for p, a in q.best_per_point_fig79.items())
            cells.append(f"{'holds' if q.holds else 'does not hold'} ({det})")
        L.append(f"| {getattr(res.qualitative[refs[0]], key).statement} | " + " | ".join(cells) + " |")
    L += ["", "## Median absolute errors per figure and algorithm (cm, deg)", "",
          "| reference | figure | algorithm | ok % | x | y | z | α | β | γ | position |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in refs:
        for fig, d in res.stats[r].items():
            for alg, s in d.items():
                L.append(f"| {_label(r)} | {fig} | {alg} | {100 * s.ok_rate:.1f} | "
                         + " | ".join(_f(getattr(s, q).median) for q in ("x", "y", "z", "alpha", "beta", "gamma"))
                         + f" | {_f(s.position_cm.median)} |")
    L += ["", "## Time", "", "| run | s |", "|---|---|"] + [f"| {k} | {v:.1f} |" for k, v in res.timing_s.items()]
    if figures:
        L += ["", "## Figures", ""] + [f"![{n}]({p.name})" for n, p in figures]
    return "\n".join(L) + "\n"


def _md_to_html(md: str, figures: list[tuple[str, Path]]) -> str:
    """The page's Markdown as HTML: headings, lists, pipe tables and embedded figures."""
    out, table = [], []

    def flush():
        if table:
            rows = [r.strip().strip("|").split(" | ") for r in table if not set(r.replace("|", "").strip()) <= {"-"}]
            h = "".join(f"<th>{html.escape(c)}</th>" for c in rows[0])
            b = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows[1:])
            out.append(f"<table><thead><tr>{h}</tr></thead><tbody>{b}</tbody></table>")
            table.clear()

    for line in md.splitlines():
        if line.startswith("|"):
            table.append(line)
            continue
        flush()
        if line.startswith("!["):
            continue
        if line.startswith("## "):
            out.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line.startswith("# "):
            out.append(f"<h1>{html.escape(line[2:])}</h1>")
        elif line.startswith("- "):
            out.append(f"<p>• {html.escape(line[2:])}</p>")
        elif line.strip():
            out.append(f"<p>{html.escape(line)}</p>")
    flush()
    for name, p in figures:
        data = base64.b64encode(p.read_bytes()).decode()
        out.append(f"<figure><img alt='{html.escape(name)}' src='data:image/png;base64,{data}'>"
                   f"<figcaption>{html.escape(name)}</figcaption></figure>")
    css = ("body{font-family:sans-serif;max-width:1200px;margin:auto;padding:0 1em}table{border-collapse:collapse;"
           "font-size:12px;margin:1em 0}td,th{border:1px solid #ccc;padding:2px 6px;text-align:left}"
           "th{background:#eee}img{max-width:100%}")
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>qadasim reproduce aparicio2021</title>"
            f"<style>{css}</style></head><body>{''.join(out)}</body></html>")


def write_reproduce(res: ReproduceResult, out_dir, figures: bool = True) -> list[Path]:
    """reproduce.json, reproduce.md, index.html and the PNG figures into ``out_dir``/report
    (``figures`` False: the ratio chart only, not the paper's figures)."""
    out = Path(out_dir) / "report"
    out.mkdir(parents=True, exist_ok=True)
    figs = _figures(res, out, figures)
    md = reproduce_markdown(res, figs)
    (out / "reproduce.md").write_text(md)
    (out / "reproduce.json").write_text(json.dumps(res.to_json(), indent=1, allow_nan=False) + "\n")
    (out / "index.html").write_text(_md_to_html(md, figs))
    return [out / "index.html", out / "reproduce.md", out / "reproduce.json", *[p for _, p in figs]]

