"""The three report pages (study, validate, design) in headless Chromium: every page loads without
a console or network error, every image loads, tables are real <table>s, and a screenshot is taken
(written to $QADASIM_SCREENSHOTS, e.g. docs/screenshots, when that is set). Markdown twins keep
every table row as wide as its header (cells with '|' escaped)."""
import os
import re
import shutil
from pathlib import Path

import pytest

from qadasim.analysis.design import DesignOptions, parse_vary, run_design
from qadasim.analysis.validate import ValidateOptions, run_validation
from qadasim.config import RaytraceOptions
from qadasim.report.design import write_design
from qadasim.report.pages import Page, Section, Table, md_cell, num, render_page
from qadasim.report.study import write_report
from qadasim.report.validate import write_validation
from qadasim.study import load_study, run_study

from chromium import chromium, inspect_page

pytestmark = pytest.mark.slow          # a heavy end-to-end check: CI runs it, -m 'not slow' skips it

STUDY = """
name = "pages"
description = "report-page test: 0.5 m grid, 3 orientations, 4 realizations"
scene = "aparicio2021"
realizations = 4
algorithms = ["epnp", "ippe"]
seed = 1
chunk_poses = 25
[poses]
grid = { x_m = [-1.0, 1.0], y_m = [-1.0, 1.0], step_m = 0.5, z_m = 0.0 }
gamma_deg = [0.0, 120.0, 240.0]
[noise]
mode = "snr"
snr_db = [10.0]
"""


@pytest.fixture(scope="module")
def pages(tmp_path_factory):
    root = tmp_path_factory.mktemp("pages")
    f = root / "pages.toml"
    f.write_text(STUDY)
    st, _, text, path = load_study(str(f))
    run_study(st, root / "study", study_text=text, base_dir=path.parent)
    write_report(root / "study")
    try:
        from qadasim.engines.raytrace import configure

        configure()
        rt = True
    except Exception:  # noqa: BLE001 — no ray tracer here: the analytic parts only
        rt = False
    res = run_validation("aparicio2021-room", ValidateOptions(quick=True, raytrace=rt, gammas_deg=(0.0, 120.0),
                                                              engine=RaytraceOptions(samples=2048, paths=128, photons=2048, bounces=2)))
    write_validation(res, root / "validate")
    d = run_design("aparicio2021", DesignOptions(vary=[parse_vary("aperture.side=2..4mm"),
                                                       parse_vary("aperture.height=1.5..3.5mm")],
                                                 steps=3, quick=True, realizations=3))
    write_design(d, root / "design")
    return {"study": root / "study" / "report", "validate": root / "validate", "design": root / "design"}


def _md_tables_consistent(text: str) -> None:
    cells = lambda line: len(re.findall(r"(?<!\\)\|", line)) - 1
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if re.fullmatch(r"\|(---\|)+", line.strip()):
            n = cells(line)
            assert cells(lines[i - 1]) == n, lines[i - 1]
            j = i + 1
            while j < len(lines) and lines[j].startswith("|"):
                assert cells(lines[j]) == n, f"row of {cells(lines[j])} cells under a {n}-cell header: {lines[j]}"
                j += 1


@pytest.mark.parametrize("kind, md", [("study", "summary.md"), ("validate", "summary.md"), ("design", "design.md")])
def test_markdown_tables_stay_valid(pages, kind, md):
    text = (pages[kind] / md).read_text()
    assert "## Conclusions" in text and "## Settings and provenance" in text
    _md_tables_consistent(text)


def test_markdown_escapes_pipes_and_numbers_print_plainly():
    page = Page("t", sections=[Section("s", tables=[Table(["effect", "mean |Δp|"], [["a|b", 29.999999999999996],
                                                                                   ["c", 0.30000000000000004]])])])
    md = render_page(page, "md")
    assert "a\\|b" in md and "| 30 |" in md and "| 0.3 |" in md and "np.float64" not in md
    _md_tables_consistent(md)
    assert num(float("nan")) == "–" and md_cell("|Δp|") == "\\|Δp\\|"
    html = render_page(page, "html")
    assert "<table>" in html and "a|b" in html and "<pre>" not in html


@pytest.mark.skipif(chromium() is None, reason="needs Debian's chromium (scripts/setup.sh installs it)")
@pytest.mark.parametrize("kind", ["study", "validate", "design"])
def test_page_renders_in_headless_chromium(pages, kind, tmp_path):
    shot = tmp_path / f"{kind}.png"
    r = inspect_page(pages[kind] / "index.html", shot)
    assert r["errors"] == []
    assert r["images"], "the page shows its figures"
    bad = [i["src"] for i in r["images"] if not (i["complete"] and i["width"] > 0)]
    assert bad == []
    assert r["tables"] >= 3 and not any(r["pre_tables"])
    assert shot.stat().st_size > 20_000
    dest = os.environ.get("QADASIM_SCREENSHOTS")
    if dest:
        Path(dest).mkdir(parents=True, exist_ok=True)
        shutil.copy(shot, Path(dest) / f"{kind}_report.png")
