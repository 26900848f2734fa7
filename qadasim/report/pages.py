"""One template system for every report page: Jinja2 templates (``templates/page.html``,
``templates/page.md``) filled from a :class:`Page` (settings and provenance, conclusions,
sections with real tables and figures, links to the data files).

HTML is escaped by Jinja2's autoescape; Markdown cells escape ``|`` (:func:`md_cell`), so a
cell holding "|Δp|" keeps its table intact. Numbers are printed plainly (:func:`num`).
"""
from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jinja2

from ..version import __version__

__all__ = ["Table", "Figure", "Section", "Page", "num", "md_cell", "render_page", "write_page"]


def num(v: Any, digits: int = 4) -> str:
    """A cell value as text: numbers to ``digits`` significant figures without float noise
    (``30`` for 29.999999999999996), None/NaN as "–", everything else ``str``."""
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return "–" if math.isnan(v) else ("∞" if v > 0 else "−∞")
        if v == 0:
            return "0"
        s = format(v, f".{digits}g")
        if "e" in s:
            m, e = s.split("e")
            return f"{m}e{int(e)}"
        return s
    try:                      # numpy scalars
        import numpy as np

        if isinstance(v, np.generic):
            return num(v.item(), digits)
    except ImportError:       # pragma: no cover
        pass
    return str(v)


def md_cell(v: Any, digits: int = 4) -> str:
    """A Markdown table cell: ``|`` escaped, line breaks removed."""
    return num(v, digits).replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


@dataclass
class Table:
    """``columns`` (header labels, units in brackets), ``rows`` (cells: numbers or text),
    ``caption``, ``digits`` (significant figures of numbers)."""

    columns: list[str]
    rows: list[list[Any]]
    caption: str = ""
    digits: int = 4


@dataclass
class Figure:
    """An image file beside the page: ``src`` (relative path), ``caption``, ``alt``."""

    src: str
    caption: str
    alt: str = ""


@dataclass
class Section:
    title: str
    paragraphs: list[str] = field(default_factory=list)
    tables: list[Table] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)
    code: str | None = None        # a preformatted block (e.g. the study TOML)


@dataclass
class Page:
    """One report page. ``settings``: (name, value) rows of the settings/provenance block;
    ``conclusions``: sentences computed from the numbers; ``links``: (label, href) data files."""

    title: str
    subtitle: str = ""
    settings: list[tuple[str, Any]] = field(default_factory=list)
    conclusions: list[str] = field(default_factory=list)
    sections: list[Section] = field(default_factory=list)
    links: list[tuple[str, str]] = field(default_factory=list)
    generated: str = field(default_factory=lambda: _dt.datetime.now().astimezone().isoformat(timespec="seconds"))
    version: str = __version__


_ENV: jinja2.Environment | None = None


def _env() -> jinja2.Environment:
    global _ENV
    if _ENV is None:
        _ENV = jinja2.Environment(loader=jinja2.FileSystemLoader(Path(__file__).with_name("templates")),
                                  autoescape=jinja2.select_autoescape(enabled_extensions=("html",)),
                                  undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True,
                                  keep_trailing_newline=True)
        _ENV.filters["num"] = num
        _ENV.filters["md"] = md_cell
    return _ENV


def render_page(page: Page, fmt: str = "html") -> str:
    """The page as ``"html"`` or ``"md"`` text."""
    return _env().get_template(f"page.{fmt}").render(page=page)


def write_page(page: Page, html_path: Path, md_path: Path | None = None) -> list[Path]:
    """Write the HTML page (and its Markdown twin); returns the paths."""
    html_path = Path(html_path)
    html_path.write_text(render_page(page, "html"), encoding="utf-8")
    out = [html_path]
    if md_path is not None:
        Path(md_path).write_text(render_page(page, "md"), encoding="utf-8")
        out.append(Path(md_path))
    return out
