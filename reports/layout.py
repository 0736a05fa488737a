"""Report pages without pyplot: every figure has its own Agg canvas, and text and tables are
placed by measuring them with that canvas's renderer, so nothing overlaps and long content
flows onto continuation pages instead of running off the page. Several small tables share a
page (``section_pages``), and every "-" cell of a table is explained in a note under it.

It is also the one home of the words a page uses for a design: ``best_label``,
``baselines_phrase`` (the paper's wording only for the paper's study: ``optimize.tradeoffs.is_paper_study``,
which also names each baseline, ``baseline_label``)."""
from __future__ import annotations

import textwrap
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Mapping, Sequence

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties
from matplotlib.table import Table

from ..optimize.tradeoffs import is_paper_study

if TYPE_CHECKING:
    from ..optimize.spec import Study

A4 = (8.27, 11.69)
LANDSCAPE = (11.69, 8.27)
MARGIN = 0.6  # in, left and right
TOP = 0.55  # in, above the page title
BOTTOM = 0.5  # in, below the last line
TABLE_ROW_SCALE = 1.4  # cell height relative to matplotlib's default
NOTE_GAP = 4.0  # pt between the notes under a table
LINE_GAP = 1.5  # pt between the lines of one paragraph


@dataclass(frozen=True)
class Page:
    """One page of a report and the stable name it is picked by (``--figures`` writes
    ``<name>.png``); continuation pages share the name of their first page."""

    name: str
    figure: Figure


def new_figure(size: tuple[float, float] = LANDSCAPE, layout: str | None = None) -> Figure:
    """A figure on its own Agg canvas (so it can be measured), untouched by pyplot state.

    Parameters
    ----------
    size : tuple of float
        Width and height (inches).
    layout : str or None
        matplotlib's layout engine, e.g. ``"constrained"``.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    fig = Figure(figsize=size, layout=layout)
    FigureCanvasAgg(fig)
    return fig


class Flow:
    """Lays text lines and tables down the page from the top, measuring each with the renderer;
    an item that would cross the bottom margin starts a continuation page."""

    def __init__(self, name: str, title: str, size: tuple[float, float] = A4, subtitle: str = ""):
        self.name, self.title, self.size = name, title, size
        self.pages: list[Page] = []
        self.shrink = 1.0  # the smallest factor a table's font was reduced by to fit the page's width
        self._new_page()
        if subtitle:
            self.text(subtitle, size=10, color="0.3", gap=8)

    # -- geometry, in figure fractions ------------------------------------------------------
    @property
    def left(self) -> float:
        return MARGIN / self.size[0]

    @property
    def width(self) -> float:
        return 1 - 2 * MARGIN / self.size[0]

    @property
    def bottom(self) -> float:
        return BOTTOM / self.size[1]

    def _points(self, pt: float) -> float:
        """A vertical distance in points as a figure fraction."""
        return pt / 72 / self.size[1]

    def _new_page(self) -> None:
        self.fig = new_figure(self.size)
        self.renderer = self.fig.canvas.get_renderer()
        self.y = 1 - TOP / self.size[1]
        title = self.title if not self.pages else f"{self.title} (continued)"
        self.pages.append(Page(self.name, self.fig))
        props = dict(fontsize=16, weight="bold", family="sans-serif")
        lines = self._wrap(title, props, self.width * self.fig.bbox.width)
        for i, line in enumerate(lines):
            self._put(line, props, self.left, gap=10 if i == len(lines) - 1 else LINE_GAP)
        self.fresh = True  # nothing but the title yet

    # -- text -------------------------------------------------------------------------------
    def heading(self, text: str) -> None:
        """A bold block heading, with some space above it; never alone at the foot of a page."""
        self.y -= self._points(4)
        if not self.fresh and self.y - self._points(48) < self.bottom:
            self._new_page()
        self.text(text, size=12, weight="bold", gap=3)

    def text(self, text: str, size: float = 8.5, indent: float = 0.0, gap: float = 2.5, mono: bool = False,
             **style) -> None:
        """A paragraph wrapped to the page width (continuation lines indented) and followed by
        ``gap`` points; kept on one page unless it is longer than a page."""
        props = dict(fontsize=size, family="monospace" if mono else "sans-serif", **style)
        x = self.left + indent / self.size[0]
        lines = self._wrap(text, props, (self.left + self.width - x) * self.fig.bbox.width)
        top = self.y
        placed = [self._put(line, props, x, gap if i == len(lines) - 1 else LINE_GAP) for i, line in enumerate(lines)]
        if self.y + self._points(gap) >= self.bottom:
            self.fresh = False
            return
        for t in placed:
            t.remove()
        self.y = top
        if not self.fresh:
            self._new_page()
            self.text(text, size, indent, gap, mono, **style)
            return
        for i, line in enumerate(lines):  # longer than a page: line by line
            if self.y - self._line_height(line, props) < self.bottom:
                self._new_page()
            self._put(line, props, x, gap if i == len(lines) - 1 else LINE_GAP)
        self.fresh = False

    def height_of(self, text: str, size: float = 8.5, gap: float = 2.5, **style) -> float:
        """The height (figure fraction) the paragraph would take on this page, measured."""
        props = dict(fontsize=size, family="sans-serif", **style)
        lines = self._wrap(text, props, self.width * self.fig.bbox.width)
        return (sum(self._line_height(line, props) for line in lines)
                + self._points(LINE_GAP * (len(lines) - 1) + gap))

    def _line_height(self, line: str, props: dict) -> float:
        t = self.fig.text(self.left, self.y, line, va="top", parse_math=False, **props)
        height = t.get_window_extent(self.renderer).height / self.fig.bbox.height
        t.remove()
        return height

    def _wrap(self, text: str, props: dict, width_px: float) -> list[str]:
        """Lines of the text no wider than width_px, by measuring them."""
        font = FontProperties(family=props["family"], size=props["fontsize"], weight=props.get("weight", "normal"))
        em = props["fontsize"] / 72 * self.fig.dpi
        chars = max(16, int(width_px / (0.6 * em)) + 12)
        while True:
            lines = textwrap.wrap(text, chars, subsequent_indent="    ", break_on_hyphens=False) or [""]
            widest = max(self.renderer.get_text_width_height_descent(line, font, ismath=False)[0] for line in lines)
            if widest <= width_px or chars <= 16:
                return lines
            chars = max(16, int(chars * 0.92))

    def _put(self, line: str, props: dict, x: float, gap: float):
        """One line at the cursor; moves the cursor below it."""
        t = self.fig.text(x, self.y, line, va="top", ha="left", parse_math=False, **props)
        self.y -= t.get_window_extent(self.renderer).height / self.fig.bbox.height + self._points(gap)
        return t

    # -- tables -----------------------------------------------------------------------------
    def table(self, columns: Sequence[str], rows: Sequence[Sequence[str]], font: float = 8.0,
              keep_with: float = 0.0) -> None:
        """The rows under their column labels; rows that do not fit continue on the next page
        (under the column labels again). ``keep_with`` is the height of what must follow the
        table on its last page (its notes): rows move on to keep it there."""
        rest = [list(r) for r in rows]
        while rest:
            fit = self._rows_that_fit(columns, rest, font, self.bottom)
            if fit == len(rest) and keep_with:
                fit = self._rows_that_fit(columns, rest, font, self.bottom + keep_with) or fit
            if fit == 0:
                self._new_page()
                fit = max(1, self._rows_that_fit(columns, rest, font, self.bottom))
            table = self._place_table(columns, rest[:fit], font)
            self.y = self._extent(table).y0 / self.fig.bbox.height - self._points(10)
            self.fresh = False
            rest = rest[fit:]
            if rest:
                self._new_page()

    def _rows_that_fit(self, columns, rows, font: float, bottom: float) -> int:
        """How many of the rows fit between the cursor and ``bottom`` (measured on a trial table
        that is removed again)."""
        count = len(rows)
        while count > 0:
            table = self._place_table(columns, rows[:count], font)
            extent = self._extent(table)
            table.axes.remove()
            if extent.y0 / self.fig.bbox.height >= bottom:
                return count
            row = extent.height / self.fig.bbox.height / (count + 1)
            count = min(count - 1, int((self.y - bottom) / row) - 2)
        return 0

    def _place_table(self, columns, rows, font: float) -> Table:
        """A table whose top left is at the cursor, its font reduced until it fits the width."""
        requested = font
        for _ in range(4):
            table = self._table_at_cursor(columns, rows, font)
            width = self._extent(table).width / self.fig.bbox.width
            if width <= self.width:
                break
            table.axes.remove()
            font *= 0.97 * self.width / width
        else:
            table = self._table_at_cursor(columns, rows, font)
        self.shrink = min(self.shrink, font / requested)
        return table

    def _table_at_cursor(self, columns, rows, font: float) -> Table:
        y = self.y - self._points(3)
        ax = self.fig.add_axes((self.left, self.bottom, self.width, max(y - self.bottom, 0.01)))
        ax.axis("off")
        table = ax.table(cellText=[list(r) for r in rows], colLabels=list(columns), loc="upper left",
                         cellLoc="center")
        table.AXESPAD = 0.0  # its top exactly at the cursor
        table.auto_set_font_size(False)
        table.set_fontsize(font)
        table.auto_set_column_width(list(range(len(columns))))
        table.scale(1.0, TABLE_ROW_SCALE)
        header_lines = max((str(c).count("\n") + 1 for c in columns), default=1)
        for (r, _), cell in table.get_celld().items():
            cell.get_text().set_parse_math(False)
            if r == 0:
                cell.set_text_props(weight="bold")
                cell.set_facecolor("0.9")
                cell.set_height(cell.get_height() * (1 + 0.75 * (header_lines - 1)))  # a unit on its own line
        return table

    def _extent(self, table: Table):
        return table.get_window_extent(self.renderer)


def text_pages(name: str, title: str, blocks: Sequence[tuple[str, Sequence[str]]], subtitle: str = "",
               size: tuple[float, float] = A4) -> list[Page]:
    """Headed blocks of monospace lines (the title, set-up and provenance pages).

    Parameters
    ----------
    name : str
        The pages' name.
    title : str
        The title at the top.
    blocks : sequence of (str, sequence of str)
        (heading, lines) blocks.
    subtitle : str
        A line under the title.
    size : tuple of float
        The page size (inches).

    Returns
    -------
    list of Page
        The pages.
    """
    flow = Flow(name, title, size, subtitle)
    for heading, lines in blocks:
        flow.heading(heading)
        for line in lines:
            flow.text(line, indent=0.2, mono=True, gap=2)
    return flow.pages


def table_pages(name: str, title: str, columns: Sequence[str], rows: Sequence[Sequence[str]],
                notes: Sequence[str] = (), landscape: bool = True, font: float = 8.0,
                dashes: Mapping[str, str] | None = None) -> list[Page]:
    """A table (strings already formatted), split over pages if long, and its notes below it
    (then a note for every column with a "-" cell).

    Parameters
    ----------
    name : str
        The pages' name.
    title : str
        The title at the top.
    columns : sequence of str
        The column headings.
    rows : sequence of sequence of str
        The table's cells.
    notes : sequence of str
        Paragraphs below the table.
    landscape : bool
        Landscape A4 pages, else portrait.
    font : float
        The table's font size (points).
    dashes : mapping of str to str or None
        Column heading -> what a "-" cell means there (see ``dash_notes``).

    Returns
    -------
    list of Page
        The pages.
    """
    flow = Flow(name, title, LANDSCAPE if landscape else A4)
    put_section(flow, section("", columns, rows, notes, dashes), font)
    return flow.pages


def plot_page(name: str, figure: Figure) -> list[Page]:
    """A figure as a one-page list, to sit among the page functions' results.

    Parameters
    ----------
    name : str
        The page's name.
    figure : matplotlib.figure.Figure
        The figure.

    Returns
    -------
    list of Page
        One page.
    """
    return [Page(name, figure)]


# -- the words for a design -----------------------------------------------------------------

DASH = "-"


def best_label(family: str) -> str:
    """The label of a family's best design on every page ("best linear_pd").

    Parameters
    ----------
    family : str
        The family's name.

    Returns
    -------
    str
        The label.
    """
    return f"best {family}"


def baselines_phrase(study: Study) -> str:
    """What the baselines are called in a page title: "the paper's gains" for the paper's
    study, else "the baselines".

    Parameters
    ----------
    study : Study
        The campaign's study.

    Returns
    -------
    str
        The phrase.
    """
    return "the paper's gains" if is_paper_study(study) else "the baselines"


# -- tables with their notes, several to a page ---------------------------------------------

def dash_notes(columns: Sequence[str], rows: Sequence[Sequence[str]], meanings: Mapping[str, str]) -> list[str]:
    """The note saying what "-" means in each column that has a "-" cell (one paragraph).

    Parameters
    ----------
    columns : sequence of str
        The column headings (a unit may be on a line of its own).
    rows : sequence of sequence of str
        The table's cells.
    meanings : mapping of str to str
        Column heading -> what "-" means there ("not computed", "no feasible design", ...);
        a column without one says "not computed".

    Returns
    -------
    list of str
        One note naming every such column, in column order; empty when no cell is "-".
    """
    parts = []
    for i, column in enumerate(columns):
        if any(i < len(row) and row[i] == DASH for row in rows):
            heading = " ".join(column.split())  # a heading's unit on a line of its own
            parts.append(f"under {heading}, {meanings.get(column) or 'not computed'}")
    return [f"'{DASH}' cells: " + "; ".join(parts) + "."] if parts else []


@dataclass(frozen=True)
class Section:
    """A headed table and its notes, one of several on a page; "-" cells are explained in a
    note below it from ``dashes`` (column heading -> what "-" means there)."""

    heading: str
    columns: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    notes: tuple[str, ...] = ()
    dashes: Mapping[str, str] = field(default_factory=dict)
    empty: str = "(nothing to show)"

    def all_notes(self) -> list[str]:
        """The section's notes, then one per column with a "-" cell."""
        return [*self.notes, *dash_notes(self.columns, self.rows, self.dashes)]


def section(heading: str, columns: Sequence[str], rows: Sequence[Sequence[str]], notes: Sequence[str] = (),
            dashes: Mapping[str, str] | None = None, empty: str = "(nothing to show)") -> Section:
    """A Section from lists (cells as given, already formatted).

    Parameters
    ----------
    heading : str
        The bold heading above the table ("" for none).
    columns : sequence of str
        The column headings (with their units).
    rows : sequence of sequence of str
        The cells.
    notes : sequence of str
        Paragraphs under the table.
    dashes : mapping of str to str or None
        Column heading -> what a "-" cell means there.
    empty : str
        The line shown instead of a table without rows.

    Returns
    -------
    Section
        The section.
    """
    return Section(heading, tuple(columns), tuple(tuple(r) for r in rows), tuple(notes), dict(dashes or {}), empty)


def put_section(flow: Flow, part: Section, font: float = 8.0, note_size: float = 8.5) -> None:
    """A section at the flow's cursor: heading, table (continuing on further pages if long) and
    its notes kept with the table's last rows.

    Parameters
    ----------
    flow : Flow
        The pages being laid out.
    part : Section
        The section.
    font : float
        The table's font size (points).
    note_size : float
        The notes' font size (points).
    """
    notes = part.all_notes()
    if part.heading:
        flow.heading(part.heading)
    if part.rows:
        flow.table(part.columns, part.rows, font,
                   keep_with=sum(flow.height_of(n, size=note_size, gap=NOTE_GAP) for n in notes))
    else:
        flow.text(part.empty, size=9, color="0.3")
    for note in notes:
        flow.text(note, size=note_size, gap=NOTE_GAP)


PACKINGS = ((LANDSCAPE, 1.0), (A4, 1.0), (LANDSCAPE, 0.9), (A4, 0.9), (LANDSCAPE, 0.8))
"""The layouts ``section_pages`` tries (page size, font scale), in order of preference."""
SMALLEST_FONT = 0.8
"""Of the font asked for: a packing whose smallest table is smaller than this, and than the
first packing's smallest table, is not used (the widest table's font is the page's width's)."""


def section_pages(name: str, title: str, sections: Sequence[Section], landscape: bool | None = None,
                  font: float = 8.0) -> list[Page]:
    """Several headed tables one after the other on as few pages as they fit.

    Parameters
    ----------
    name : str
        The pages' name.
    title : str
        The title at the top.
    sections : sequence of Section
        The tables, in order.
    landscape : bool or None
        Landscape A4 pages, portrait, or (None) the packing of PACKINGS that takes the fewest
        pages with no table smaller than SMALLEST_FONT allows; of those, portrait when its tables
        keep their full font (narrow tables fill a portrait page rather than half a landscape
        one), else the first.
    font : float
        The tables' font size (points).

    Returns
    -------
    list of Page
        The pages (none without sections).
    """
    if not sections:
        return []
    if landscape is not None:
        return _laid_out(name, title, sections, LANDSCAPE if landscape else A4, font, 1.0).pages
    best, floor = None, SMALLEST_FONT
    for i, (size, scale) in enumerate(PACKINGS):
        flow = _laid_out(name, title, sections, size, font, scale)
        smallest = scale * flow.shrink
        if i == 0:
            floor = min(floor, smallest) - 0.02
        elif smallest < floor:
            continue
        rank = (len(flow.pages), 0 if size == A4 and smallest == 1.0 else 1, i)
        if best is None or rank < best[0]:
            best = (rank, flow)
    return best[1].pages


def _laid_out(name: str, title: str, sections: Sequence[Section], size: tuple[float, float], font: float,
              scale: float) -> Flow:
    flow = Flow(name, title, size)
    for part in sections:
        put_section(flow, part, font * scale, 8.5 * scale)
    return flow


__all__ = ["A4", "LANDSCAPE", "DASH", "Page", "new_figure", "Flow", "text_pages", "table_pages", "plot_page",
           "best_label", "baselines_phrase", "dash_notes", "Section", "section",
           "put_section", "section_pages"]
