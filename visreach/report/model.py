"""The report as data: its sections and figures, built first from the analysis, then written out as
report.json and report.html (write.py) without further computation.

A section that cannot be built, or a figure that cannot be drawn, becomes a visible note in its place
(and a line in the log); the rest of the report is still written.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Callable, Mapping, Sequence

from . import html as H


@dataclass(frozen=True)
class Figure:
    name: str  # file stem under DIR/report/
    png: bytes
    alt: str
    caption: str = ""

    @property
    def path(self) -> str:
        return f"report/{self.name}.png"

    def html(self) -> str:
        return H.img(self.png, self.alt, self.caption)


@dataclass(frozen=True)
class Problem:
    """Something the report could not show, and why."""

    where: str  # section or figure name
    what: str

    def html(self) -> str:
        return f'<p class="note">Not shown: {H.esc(self.where)} ({H.esc(self.what)}).</p>'

    def to_json(self) -> dict:
        return {"where": self.where, "problem": self.what}


@dataclass(frozen=True)
class Section:
    anchor: str
    heading: str
    html: str  # the section's body
    json: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))  # top-level keys of report.json
    figures: tuple[Figure, ...] = ()
    problems: tuple[Problem, ...] = ()


@dataclass(frozen=True)
class SectionBuilder:
    """One kind of section: `build(context)` returns its sections (one or several, in page order).

    `json_defaults` are the report.json keys it fills, with the values they keep when it fails, so
    that readers of report.json always find them."""

    name: str
    heading: str
    build: Callable[[Any], Sequence[Section]]
    json_defaults: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))


@dataclass(frozen=True)
class Report:
    meta: Mapping[str, Any]  # report_version, visreach_version, spec, spec_file, overrides
    notes: tuple[str, ...]
    sections: tuple[Section, ...]
    renders: int
    seconds: float

    @property
    def figures(self) -> tuple[Figure, ...]:
        return tuple(f for s in self.sections for f in s.figures)

    @property
    def problems(self) -> tuple[Problem, ...]:
        return tuple(p for s in self.sections for p in s.problems)


def describe(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


class Sketchbook:
    """A section's figures while it is built: each drawing is isolated, so that one that fails costs
    only itself, as a note in the page and a line in the log."""

    def __init__(self, log: Callable[[str], None]):
        self.log, self.figures, self.problems = log, [], []

    def draw(self, name: str, alt: str, caption: str | Callable[[Any], str], fn: Callable, *args, **kwargs):
        """(html, extra): the figure's HTML (or a note saying why it is missing) and what `fn` returned
        besides the PNG (error_maps' statistics), None when it failed or returned only bytes."""
        try:
            out = fn(*args, **kwargs)
        except Exception as exc:  # a figure's failure must stay its own
            return self.problem(f"figure {name}", describe(exc)), None
        png, extra = (out if isinstance(out, tuple) else (out, None))
        if png is None:
            return "", extra
        figure = Figure(name, png, alt, caption(extra) if callable(caption) else caption)
        self.figures.append(figure)
        return figure.html(), extra

    def problem(self, where: str, what: str) -> str:
        p = Problem(where, what)
        self.problems.append(p)
        self.log(f"report: {where} not shown ({what})")
        return p.html()

    def path(self, name: str) -> str | None:
        """report/NAME.png when that figure was drawn."""
        return next((f.path for f in self.figures if f.name == name), None)

    def section(self, anchor: str, heading: str, html: str, json: Mapping[str, Any]) -> Section:
        return Section(anchor, heading, html, MappingProxyType(dict(json)), tuple(self.figures), tuple(self.problems))


def failed_section(builder: SectionBuilder, exc: BaseException, log: Callable[[str], None]) -> Section:
    p = Problem(f"section {builder.heading!r}", describe(exc))
    log(f"report: {p.where} could not be built ({p.what}); the rest of the report is written")
    return Section(builder.name, builder.heading, p.html(), builder.json_defaults, (), (p,))
