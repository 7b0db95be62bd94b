"""Annotated heatmaps of one property over two parameters (the paper's Figures 3-6).

Everything here works on a plain vectorised function ``{name: array} -> array``, so a closed form,
an artifact's evaluator or a test double can be drawn the same way. Computing the grid is separate
from drawing it: the grid (values, masks, zones) is what tests check, the picture is its rendering.
matplotlib is imported only when a picture is drawn, and through ``Figure`` + the Agg canvas
rather than pyplot, so drawing never changes the caller's global backend.
"""

from __future__ import annotations

import itertools
import math
import operator
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from radrv.errors import RadrvError

if TYPE_CHECKING:
    from matplotlib.axes import Axes

VectorFunction = Callable[[Mapping[str, np.ndarray]], np.ndarray]
"""Maps parameter name -> 1-D array of coordinates (all the same length) to an array of values."""

FORMATS = ("png", "svg", "pdf")
_COMPARISONS: dict[str, Callable[[np.ndarray, float], np.ndarray]] = {
    ">=": operator.ge,
    ">": operator.gt,
    "<=": operator.le,
    "<": operator.lt,
}
_SPELLINGS = {"≥": ">=", "≤": "<=", "=>": ">=", "=<": "<="}
_SHOWN = {">=": "≥", "<=": "≤", ">": ">", "<": "<"}
_HATCHES = ("/", "\\", "x", "o", "+", ".")
_MASK_GREYS = ("#8c8c8c", "#b4b4b4", "#d9d9d9")
_INK = "#262626"
_LABEL_BOX_PAD = 0.3  # in font sizes
_LABEL_BOX = {"boxstyle": f"round,pad={_LABEL_BOX_PAD}", "fc": "white", "ec": _INK, "alpha": 0.85}
_BOUNDARY_TOLERANCE = 1e-12


@dataclass(frozen=True)
class Zone:
    """A named region of the plane where the value satisfies one comparison, e.g. Safe Zone: >= 0.6."""

    name: str
    op: str
    threshold: float

    def contains(self, values: np.ndarray) -> np.ndarray:
        """Boolean mask of the values inside the zone (NaN is never inside)."""
        with np.errstate(invalid="ignore"):
            return _COMPARISONS[self.op](values, self.threshold) & np.isfinite(values)

    @property
    def condition(self) -> str:
        """The condition as shown in the legend, e.g. '≥ 0.6'."""
        return f"{_SHOWN[self.op]} {self.threshold:g}"


@dataclass(frozen=True)
class Contour:
    """A level line, optionally named (e.g. 0.5 = Safety Threshold)."""

    level: float
    name: str | None = None

    @property
    def label(self) -> str:
        return f"{self.level:g} {self.name}" if self.name else f"{self.level:g}"


@dataclass(frozen=True)
class Axis:
    """A parameter drawn along one axis, over the closed interval [low, high]."""

    name: str
    low: float
    high: float


@dataclass
class Grid:
    """The values drawn: ``values[i, j]`` is the property at ``y = ys[i]``, ``x = xs[j]``.

    Masked points hold NaN; ``masks`` says why each was masked (reason -> boolean array).
    """

    x: Axis
    y: Axis
    xs: np.ndarray
    ys: np.ndarray
    values: np.ndarray
    masks: dict[str, np.ndarray]
    point: dict[str, float]

    @property
    def masked(self) -> np.ndarray:
        """Every point not drawn in colour, whatever the reason."""
        total = np.zeros(self.values.shape, dtype=bool)
        for mask in self.masks.values():
            total |= mask
        return total

    def zone_mask(self, zone: Zone) -> np.ndarray:
        """The drawn (unmasked) points inside ``zone``."""
        return zone.contains(self.values)


@dataclass
class Heatmap:
    """What was drawn: the grid, where each zone's label went, and notes worth telling the user."""

    grid: Grid
    zone_labels: dict[str, tuple[float, float]]
    notes: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Labels:
    """Texts of the picture; ``value`` names the colour bar (e.g. 'P=?[F s=7]' or 'expected reward')."""

    title: str
    value: str


def parse_number(text: str, what: str) -> float:
    """A decimal or fraction ('0.9', '9/10'); anything else is a one-line error naming ``what``."""
    try:
        number = float(Fraction(text.strip()))
    except (ValueError, ZeroDivisionError):
        raise RadrvError(f"{what}: {text.strip()!r} is not a number") from None
    return number


def parse_point(text: str, what: str) -> dict[str, float]:
    """``'P2=0.9,P4=7/10'`` -> {'P2': 0.9, 'P4': 0.7}; each name once."""
    point: dict[str, float] = {}
    for item in _items(text):
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name.isidentifier():
            raise RadrvError(f"{what}: {item!r} is not NAME=VALUE (e.g. 'P2=0.9')")
        if name in point:
            raise RadrvError(f"{what}: {name!r} is given twice")
        point[name] = parse_number(value, f"{what}: {name}")
    return point


def parse_zones(text: str) -> list[Zone]:
    """``'Safe Zone:>=0.6,High Risk:<0.5'`` -> zones; names may not contain ',' or ':'."""
    zones: list[Zone] = []
    for item in _items(text):
        name, sep, condition = item.rpartition(":")
        condition = condition.strip()
        op = next((o for o in (*_SPELLINGS, *_COMPARISONS) if condition.startswith(o)), None)
        if not sep or not name.strip() or op is None:
            raise RadrvError(
                f"--zones: {item!r} is not NAME:OP VALUE with OP one of >=, >, <=, < (e.g. 'Safe Zone:>=0.6')"
            )
        threshold = parse_number(condition[len(op) :], f"--zones: {name.strip()!r}")
        zones.append(Zone(name.strip(), _SPELLINGS.get(op, op), threshold))
    names = [z.name for z in zones]
    if len(set(names)) != len(names):
        raise RadrvError(f"--zones: zone names must differ, got {', '.join(names)}")
    return zones


def parse_contours(text: str) -> list[Contour]:
    """``'0.5,0.6'`` or ``'0.5=Safety Threshold,0.8=Critical Risk'`` -> contours."""
    contours: list[Contour] = []
    for item in _items(text):
        level, _, name = item.partition("=")
        contours.append(Contour(parse_number(level, "--contours"), name.strip() or None))
    return contours


def parse_range(text: str, what: str) -> tuple[float, float]:
    """``'0:1'`` -> (0.0, 1.0); the low end must be below the high end."""
    low, sep, high = text.partition(":")
    if not sep:
        raise RadrvError(f"{what}: {text!r} is not LOW:HIGH (e.g. 0:1)")
    lo, hi = parse_number(low, what), parse_number(high, what)
    if not lo < hi:
        raise RadrvError(f"{what}: the low end {lo:g} must be below the high end {hi:g}")
    return lo, hi


def _items(text: str) -> list[str]:
    return [item.strip() for item in text.split(",") if item.strip()]


def compute_grid(
    func: VectorFunction,
    x: Axis,
    y: Axis,
    fixed: Mapping[str, float],
    resolution: int,
    *,
    scale: float = 1.0,
    region: Mapping[str, tuple[float, float]] | None = None,
    well_defined: VectorFunction | None = None,
) -> Grid:
    """Evaluate ``scale * func`` on a ``resolution`` x ``resolution`` grid, masking what must not be shown.

    Masked: points outside ``region`` (name -> (low, high)), points where ``well_defined`` is false
    (a row of the chain would not be a distribution), and points where the value is not finite.
    """
    if resolution < 2:
        raise RadrvError(f"--resolution: need at least 2 points per axis, got {resolution}")
    xs = np.linspace(x.low, x.high, resolution)
    ys = np.linspace(y.low, y.high, resolution)
    gx, gy = np.meshgrid(xs, ys)
    # the fixed parameters stay scalars: they broadcast, and the evaluator substitutes them first
    arrays: dict[str, Any] = {name: np.float64(value) for name, value in fixed.items()}
    arrays[x.name], arrays[y.name] = gx.ravel(), gy.ravel()
    masks: dict[str, np.ndarray] = {}
    if region:
        outside = np.zeros(gx.size, dtype=bool)
        for name, (low, high) in region.items():
            if name in arrays:
                coords = arrays[name]
                outside |= (coords < low - _BOUNDARY_TOLERANCE) | (coords > high + _BOUNDARY_TOLERANCE)
        masks["outside the declared region"] = outside.reshape(gx.shape)
    if well_defined is not None:
        ok = np.broadcast_to(np.asarray(well_defined(arrays), dtype=bool), (gx.size,))
        masks["a row is not a distribution"] = ~ok.reshape(gx.shape)
    with np.errstate(all="ignore"):
        values = scale * np.asarray(func(arrays), dtype=float).reshape(gx.shape)
    masks["undefined (division by zero)"] = ~np.isfinite(values)
    masks = {reason: mask for reason, mask in masks.items() if mask.any()}
    grid = Grid(x, y, xs, ys, values, masks, dict(fixed))
    grid.values = np.where(grid.masked, np.nan, values)
    return grid


def zone_label_point(
    grid: Grid,
    mask: np.ndarray,
    box: tuple[float, float] = (0.0, 0.0),
    margins: Sequence[float] = (1.6, 1.3, 1.0),
) -> tuple[tuple[float, float], bool] | None:
    """Where to write a zone's name: a point of ``mask`` whose surrounding label box stays inside it.

    ``box`` is the label's (width, height) as fractions of the axes. Among the points where the box,
    enlarged by the first of ``margins`` that leaves room, fits wholly inside the zone, take the
    one nearest their centre; if it fits
    nowhere, fall back to the point of the zone farthest from its edge and from the frame. Returns
    the point and whether the box fits there, or None for an empty zone.
    """
    if not mask.any():
        return None
    rows, cols = mask.shape
    for margin in margins:
        half_w = math.ceil(margin * box[0] / 2 * (cols - 1))
        half_h = math.ceil(margin * box[1] / 2 * (rows - 1))
        fits = _box_fits(mask, half_h, half_w)
        if fits.any():
            fit_rows, fit_cols = np.nonzero(fits)
            pick = int(np.argmin((fit_rows - fit_rows.mean()) ** 2 + (fit_cols - fit_cols.mean()) ** 2))
            return (float(grid.xs[fit_cols[pick]]), float(grid.ys[fit_rows[pick]])), True
    return _deepest_point(grid, mask), False


def _box_fits(mask: np.ndarray, half_h: int, half_w: int) -> np.ndarray:
    """Cells where a (2*half_h+1) x (2*half_w+1) box centred there lies inside ``mask`` and the frame."""
    rows, cols = mask.shape
    fits = np.zeros(mask.shape, dtype=bool)
    if 2 * half_h + 1 > rows or 2 * half_w + 1 > cols:
        return fits
    table = np.zeros((rows + 1, cols + 1), dtype=np.int64)
    table[1:, 1:] = mask.astype(np.int64).cumsum(axis=0).cumsum(axis=1)
    height, width = 2 * half_h + 1, 2 * half_w + 1
    counts = (
        table[height:, width:] - table[:-height, width:] - table[height:, :-width] + table[:-height, :-width]
    )
    fits[half_h : rows - half_h, half_w : cols - half_w] = counts == height * width
    return fits


def _deepest_point(grid: Grid, mask: np.ndarray) -> tuple[float, float]:
    """The point of a non-empty ``mask`` farthest (axes-relative) from the zone's edge and the frame."""
    step = max(1, math.ceil(max(mask.shape) / 64))
    coarse = mask[::step, ::step]
    if not coarse.any():
        rows, cols = np.nonzero(mask)
        middle = int(np.argmin((rows - rows.mean()) ** 2 + (cols - cols.mean()) ** 2))
        return float(grid.xs[cols[middle]]), float(grid.ys[rows[middle]])
    rows, cols = np.indices(coarse.shape)
    u = cols / max(coarse.shape[1] - 1, 1)
    v = rows / max(coarse.shape[0] - 1, 1)
    inside_u, inside_v = u[coarse], v[coarse]
    clearance = np.minimum.reduce([inside_u, 1 - inside_u, inside_v, 1 - inside_v])
    out_u, out_v = u[~coarse], v[~coarse]
    for start in range(0, out_u.size, 2048):
        du = inside_u[:, None] - out_u[None, start : start + 2048]
        dv = inside_v[:, None] - out_v[None, start : start + 2048]
        clearance = np.minimum(clearance, np.sqrt(du * du + dv * dv).min(axis=1))
    best = int(np.argmax(clearance))
    i, j = rows[coarse][best] * step, cols[coarse][best] * step
    return float(grid.xs[j]), float(grid.ys[i])


def plot_heatmap(
    func: VectorFunction,
    x: Axis,
    y: Axis,
    fixed: Mapping[str, float],
    output: str | Path,
    *,
    labels: Labels,
    contours: Sequence[Contour] = (),
    zones: Sequence[Zone] = (),
    resolution: int = 400,
    scale: float = 1.0,
    region: Mapping[str, tuple[float, float]] | None = None,
    well_defined: VectorFunction | None = None,
) -> Heatmap:
    """Compute the grid and draw it to ``output`` (format from its suffix); return what was drawn."""
    fmt = output_format(output)
    grid = compute_grid(func, x, y, fixed, resolution, scale=scale, region=region, well_defined=well_defined)
    heatmap = Heatmap(grid, {}, _notes(grid, contours, zones))
    _draw(heatmap, labels, contours, zones, Path(output), fmt)
    return heatmap


def output_format(output: str | Path) -> str:
    """The picture format named by the file's suffix; only png, svg and pdf are drawn."""
    fmt = Path(output).suffix.lower().lstrip(".")
    if fmt not in FORMATS:
        raise RadrvError(f"-o: {str(output)!r} must end in .png, .svg or .pdf")
    return fmt


def _notes(grid: Grid, contours: Sequence[Contour], zones: Sequence[Zone]) -> list[str]:
    """Say what the picture cannot show: absent contours, empty zones, masked points."""
    notes: list[str] = []
    finite = grid.values[np.isfinite(grid.values)]
    if finite.size == 0:
        notes.append("no point of the plotted range can be drawn: every point is masked")
        return notes
    low, high = float(finite.min()), float(finite.max())
    for contour in contours:
        if not low < contour.level < high:
            notes.append(f"contour {contour.label} does not occur: the values lie in [{low:.4g}, {high:.4g}]")
    for zone in zones:
        if not grid.zone_mask(zone).any():
            notes.append(f"zone {zone.name!r} ({zone.condition}) is empty in the plotted range")
    for reason, mask in grid.masks.items():
        share = 100.0 * mask.mean()
        notes.append(f"{share:.1f}% of the grid is masked (grey): {reason}")
    return notes


def _draw(
    heatmap: Heatmap,
    labels: Labels,
    contours: Sequence[Contour],
    zones: Sequence[Zone],
    output: Path,
    fmt: str,
) -> None:
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    grid = heatmap.grid
    extent = (grid.x.low, grid.x.high, grid.y.low, grid.y.high)
    style = {"hatch.color": _INK, "hatch.linewidth": 0.7, "font.size": 10}
    with matplotlib.rc_context(style):
        fig = Figure(figsize=(6.4, 5.6), layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        values = np.ma.masked_invalid(grid.values)
        image = ax.imshow(values, origin="lower", extent=extent, aspect="auto", cmap="viridis")
        if values.count():  # a colour bar of nothing would show a made-up scale
            fig.colorbar(image, ax=ax, label=labels.value)
        handles: list[Patch | Line2D] = []
        for (reason, mask), grey in zip(grid.masks.items(), _MASK_GREYS, strict=False):
            shade = ListedColormap([grey])
            shown = np.ma.masked_where(~mask, mask)
            ax.imshow(shown, origin="lower", extent=extent, aspect="auto", cmap=shade)
            handles.append(Patch(facecolor=grey, edgecolor="none", label=f"masked: {reason}"))
        gx, gy = np.meshgrid(grid.xs, grid.ys)
        drawn = [zone for zone in zones if grid.zone_mask(zone).any()]
        for zone, hatch in zip(drawn, itertools.cycle(_HATCHES)):
            inside = grid.zone_mask(zone).astype(float)
            for colour, width in (("white", 2.2), (_INK, 0.8)):  # a light halo keeps dark hatching visible
                hatched = ax.contourf(gx, gy, inside, levels=[0.5, 1.5], colors="none", hatches=[hatch])
                hatched.set_hatchcolor(colour)
                hatched.set_hatch_linewidth(width)
            ax.contour(gx, gy, inside, levels=[0.5], colors=_INK, linewidths=0.8)
            key = f"{zone.name} ({zone.condition})"  # hatched denser in the small key, or it may look empty
            handles.append(Patch(facecolor="white", edgecolor=_INK, hatch=hatch * 3, label=key))
        levels = sorted({c.level for c in contours if np.nanmin(values) < c.level < np.nanmax(values)})
        if levels:
            names = {c.level: c.label for c in contours}
            lines = ax.contour(
                gx, gy, values, levels=levels, colors="red", linestyles="dashed", linewidths=1.6
            )
            for text in ax.clabel(lines, fmt=names, fontsize=9, inline=True):
                text.set_bbox({"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8})
            handles.append(Line2D([], [], color="red", linestyle="dashed", label="contour (its level)"))
        ax.set_xlim(grid.x.low, grid.x.high)
        ax.set_ylim(grid.y.low, grid.y.high)
        ax.set_xlabel(grid.x.name)
        ax.set_ylabel(grid.y.name)
        ax.set_title(labels.title, fontsize=11)
        if handles:
            fig.legend(
                handles=handles,
                loc="outside lower center",
                ncol=2,
                frameon=False,
                fontsize=9,
                handlelength=2.6,
                handleheight=1.3,
            )
        fig.canvas.draw()
        for zone in drawn:
            _place_zone_label(heatmap, ax, zone)
        fig.savefig(output, format=fmt, dpi=100)


def _place_zone_label(heatmap: Heatmap, ax: Axes, zone: Zone) -> None:
    """Write the zone's name inside it, shrinking the font until it fits; else point at it with an arrow.

    ``heatmap.zone_labels`` records the point inside the zone that the label marks.
    """
    text = ax.text(0, 0, zone.name, ha="center", va="center", fontweight="bold", bbox=_LABEL_BOX)
    renderer = ax.figure.canvas.get_renderer()
    frame = ax.get_window_extent(renderer)
    mask = heatmap.grid.zone_mask(zone)
    # roomy at any size first, then tight at any size: a smaller label with space around it reads better
    attempts = [(margins, size) for margins in ((1.6, 1.3), (1.0,)) for size in (11, 9.5, 8)]
    for margins, size in attempts:
        text.set_fontsize(size)
        extent = text.get_window_extent(renderer)  # the text alone: add the rounded box's padding
        pad = 2 * _LABEL_BOX_PAD * size * ax.figure.dpi / 72
        box = ((extent.width + pad) / frame.width, (extent.height + pad) / frame.height)
        spot, fits = zone_label_point(heatmap.grid, mask, box, margins)
        if fits:
            text.set_position(spot)
            break
    else:
        from matplotlib.patheffects import withStroke

        halo = withStroke(linewidth=3.5, foreground="white")  # the arrow must show on dark colours too
        text.remove()
        spot = _deepest_point(heatmap.grid, mask)
        u, v = ax.transAxes.inverted().transform(ax.transData.transform(spot))
        towards = np.array([0.5 - u, 0.5 - v])
        towards = towards / (np.hypot(*towards) or 1.0)
        tu, tv = np.clip(np.array([u, v]) + 0.28 * towards, 0.15, 0.85)
        ax.annotate(
            zone.name,
            xy=spot,
            xytext=(tu, tv),
            textcoords="axes fraction",
            ha="center",
            va="center",
            fontsize=9.5,
            fontweight="bold",
            bbox=_LABEL_BOX,
            arrowprops={"arrowstyle": "->", "color": _INK, "linewidth": 1.3, "path_effects": [halo]},
        )
        heatmap.notes.append(f"zone {zone.name!r} is too small for its label: an arrow points at it")
    heatmap.zone_labels[zone.name] = spot
