"""Maps a reviewer can read: classed rasters over hillshade with the release outline, a scale bar,
a north arrow and a legend with units, nodata masked (``quicklook.png`` of a run,
``probability.png`` of an ensemble).

Arrays here are north-up (row 0 = largest y, as the files), with an extent
``(x0, x1, y0, y1)`` of the cells' outer edges. ``quicklook.png`` is drawn through Pillow
(``engine.render``): the plotting library's import and first figure were 0.8 s of CPU of a
tiny run's 1.8 s. ``probability.png`` (an ensemble's, made once per ensemble) keeps the
plotting library's object API with the Agg canvas, no pyplot.
"""

from __future__ import annotations

import math

import numpy as np

# intensity.tif's classes: value -> (label, RGBA); 255 is its nodata
INTENSITY_CLASSES = {0: ("not reached", (0, 0, 0, 0)), 1: ("low", (255, 221, 0, 255)),
                     2: ("medium", (30, 100, 230, 255)), 3: ("high", (215, 25, 28, 255))}
INTENSITY_COLORMAP = {k: rgba for k, (_, rgba) in INTENSITY_CLASSES.items()} | {255: (0, 0, 0, 0)}


def hillshade(z: np.ndarray, dx: float, dy: float, azimuth: float = 315.0, altitude: float = 45.0) -> np.ndarray:
    """Hillshade (0-1) of a north-up elevation grid lit from ``azimuth`` (deg clockwise from
    north) at ``altitude``; NaN where z is NaN (nodata) or a neighbour is."""
    zy, zx = np.gradient(z, dy, dx)
    zy = -zy  # north-up rows: y falls with the row index
    az, alt = math.radians(azimuth), math.radians(altitude)
    slope = np.arctan(np.hypot(zx, zy))
    aspect = np.arctan2(-zx, -zy)
    shade = np.sin(alt) * np.cos(slope) + np.cos(alt) * np.sin(slope) * np.cos(az - aspect)
    return np.clip(shade, 0.0, 1.0)


def nice_levels(vmax: float, start: float = 0.0, fixed: tuple[float, ...] = ()) -> list[float]:
    """Class edges from ``start`` up to past ``vmax`` on a 1-2-5 series (with ``fixed`` edges,
    e.g. zoning thresholds, kept), at most 7 classes."""
    if not np.isfinite(vmax) or vmax <= start:
        return [start, start + 1.0] if start > 0 else [0.0, 1.0]
    series = sorted({m * 10.0 ** e for e in range(-3, 5) for m in (1, 2, 5)} | set(fixed))
    inner = [v for v in series if start < v < vmax]
    while len(inner) > 5:  # drop the smallest edges, keeping the fixed ones
        free = [v for v in inner if v not in fixed]
        if not free:
            break
        inner.remove(free[0])
    # past the series' top (a run whose peak pressure exceeds 5e4 kPa): the next power of ten
    top = next((v for v in series if v >= vmax), 10.0 ** math.ceil(math.log10(vmax)))
    return [start, *inner, top]


def _scale_bar(ax, extent) -> None:
    x0, x1, y0, y1 = extent
    w = x1 - x0
    target = w / 4.0
    e = 10.0 ** math.floor(math.log10(target))
    length = max(m * e for m in (1, 2, 5) if m * e <= target)
    bx, by = x0 + 0.05 * w, y0 + 0.06 * (y1 - y0)
    for lw, c in ((6, "white"), (3, "black")):
        ax.plot([bx, bx + length], [by, by], "-", color=c, lw=lw, solid_capstyle="butt", zorder=10)
    label = f"{length / 1000:g} km" if length >= 1000 else f"{length:g} m"
    ax.text(bx + length / 2, by + 0.025 * (y1 - y0), label, ha="center", va="bottom", fontsize=8, zorder=11,
            bbox=dict(facecolor="white", edgecolor="none", alpha=0.7, pad=1))


def _north_arrow(ax) -> None:
    # a fixed size in points, whatever the axes' height (a flume's map is a thin strip)
    ax.annotate("N", xy=(0.95, 0.96), xytext=(0, -28), xycoords="axes fraction", textcoords="offset points",
                ha="center", va="center", fontsize=9, fontweight="bold", zorder=11,
                arrowprops=dict(facecolor="black", edgecolor="white", width=3, headwidth=10, headlength=8),
                bbox=dict(facecolor="white", edgecolor="none", alpha=0.7, pad=1))


def crop_extent(extent, shape, mask: np.ndarray, margin: float = 0.15) -> tuple[float, float, float, float]:
    """The extent of the cells where ``mask`` (north-up) holds, widened by ``margin`` of its size
    on each side (at least 10 cells), within ``extent``; the whole extent where mask is empty."""
    if not mask.any():
        return extent
    x0, x1, y0, y1 = extent
    ny, nx = shape
    dx, dy = (x1 - x0) / nx, (y1 - y0) / ny
    rows, cols = np.nonzero(mask)
    cx0, cx1 = x0 + cols.min() * dx, x0 + (cols.max() + 1) * dx
    cy1, cy0 = y1 - rows.min() * dy, y1 - (rows.max() + 1) * dy
    mx = max(margin * (cx1 - cx0), 10 * dx)
    my = max(margin * (cy1 - cy0), 10 * dy)
    return (max(x0, cx0 - mx), min(x1, cx1 + mx), max(y0, cy0 - my), min(y1, cy1 + my))


def map_panel(ax, extent, shade: np.ndarray | None, grid: np.ndarray | None, *, title: str, label: str = "",
              levels: list[float] | None = None, cmap: str = "viridis", classes: dict | None = None,
              outline: np.ndarray | None = None, outline_label: str = "release", view=None, fig=None) -> None:
    """One map: ``grid`` (north-up, NaN = not drawn) classed by ``levels`` (a colour bar with
    ``label``, its units) or, with ``classes`` (value -> (name, RGBA)), by class (a legend), over
    the hillshade (nodata cells, NaN, left white), ``outline`` (a boolean grid) drawn as a black
    contour, cropped to ``view``; scale bar and north arrow."""
    from matplotlib import colors
    from matplotlib.patches import Patch

    x0, x1, y0, y1 = extent
    v = view or extent
    wide = (v[3] - v[2]) < 0.4 * (v[1] - v[0])  # a strip (a flume): colour bar and legend below it
    if shade is not None:
        grey = colors.ListedColormap(np.linspace(0.25, 1.0, 64)[:, None].repeat(3, 1)).with_extremes(bad="white")
        ax.imshow(np.ma.masked_invalid(shade), extent=extent, origin="upper", cmap=grey, vmin=0, vmax=1,
                  interpolation="nearest")
    if grid is not None and classes is not None:
        keys = sorted(k for k in classes if k > 0)
        cm = colors.ListedColormap([np.array(classes[k][1]) / 255.0 for k in keys])
        norm = colors.BoundaryNorm([k - 0.5 for k in keys] + [keys[-1] + 0.5], cm.N)
        g = np.ma.masked_where(~np.isfinite(grid) | (grid <= 0), grid)
        ax.imshow(g, extent=extent, origin="upper", cmap=cm, norm=norm, alpha=0.85, interpolation="nearest")
        handles = [Patch(facecolor=np.array(classes[k][1]) / 255.0, edgecolor="k", lw=0.5, label=classes[k][0])
                   for k in keys]
        # beside the map, where the others have their colour bar (inside it covered the scale bar)
        where = dict(loc="upper center", bbox_to_anchor=(0.5, -0.45), ncol=len(keys)) if wide else \
            dict(loc="center left", bbox_to_anchor=(1.02, 0.5))
        ax.legend(handles=handles, fontsize=7, title=label, title_fontsize=8, framealpha=0.85, **where)
    elif grid is not None:
        levels = levels or nice_levels(float(np.nanmax(grid)) if np.isfinite(grid).any() else 1.0)
        cm = colors.ListedColormap(_colours(cmap, len(levels) - 1))
        norm = colors.BoundaryNorm(levels, cm.N)
        g = np.ma.masked_invalid(grid)
        im = ax.imshow(g, extent=extent, origin="upper", cmap=cm, norm=norm, alpha=0.9, interpolation="nearest")
        if fig is not None:
            cb = fig.colorbar(im, ax=ax, shrink=0.85, ticks=levels, spacing="uniform",
                              location="bottom" if wide else "right", aspect=40 if wide else 20)
            cb.set_label(label)
            (cb.ax.set_xticklabels if wide else cb.ax.set_yticklabels)([f"{t:g}" for t in levels])
    if outline is not None and outline.any():
        ny, nx = outline.shape
        xs = x0 + (np.arange(nx) + 0.5) * (x1 - x0) / nx
        ys = y1 - (np.arange(ny) + 0.5) * (y1 - y0) / ny
        ax.contour(xs, ys, outline.astype(float), levels=[0.5], colors="black", linewidths=1.2)
        title = f"{title} (black line: {outline_label})"
    ax.set_xlim(v[0], v[1])
    ax.set_ylim(v[2], v[3])
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("easting (m)", fontsize=8)
    ax.set_ylabel("northing (m)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.ticklabel_format(useOffset=False, style="plain")
    _scale_bar(ax, v)
    _north_arrow(ax)


def _colours(name: str, n: int) -> np.ndarray:
    from matplotlib import colormaps

    return colormaps[name](np.linspace(0.1, 0.95, n)) if n > 1 else colormaps[name]([0.7])


def figure(n_panels: int, aspect: float, cols: int = 2):
    """A figure of ``n_panels`` axes in a grid of ``cols`` columns sized for maps of ``aspect``
    (height / width), and its axes (flat)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    cols = 1 if aspect < 0.4 else min(cols, n_panels)  # wide maps (a flume) one above the other
    rows = math.ceil(n_panels / cols)
    w = 6.2 * cols if cols > 1 else 11.0
    h = rows * max(2.6, min(8.0, (w / cols - 2.0) * aspect + 1.2))
    fig = Figure(figsize=(w, h), layout="constrained")
    FigureCanvasAgg(fig)
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    for ax in axes[n_panels:]:
        ax.set_visible(False)
    return fig, list(axes[:n_panels])


def _front_panel(ax, front, extra) -> None:
    ft, fx = front
    ax.plot(ft, fx, "-", label="front")
    for k, (tt, xx) in (extra or {}).items():
        ax.plot(tt, xx, "--", label=k)
    ax.set_xlabel("t (s)", fontsize=8)
    ax.set_ylabel("front distance from the runout origin (m)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("front against time", fontsize=10)


DPI = 110  # pixels per inch of the figures (quicklook.png and probability.png)


def _window(extent, shape, view):
    """The rows and columns (slices) of a north-up grid of ``extent`` that cover ``view``, and
    the extent of that window."""
    x0, x1, y0, y1 = extent
    ny, nx = shape
    dx, dy = (x1 - x0) / nx, (y1 - y0) / ny
    c0 = max(0, int(math.floor((view[0] - x0) / dx)))
    c1 = min(nx, int(math.ceil((view[1] - x0) / dx)))
    r0 = max(0, int(math.floor((y1 - view[3]) / dy)))
    r1 = min(ny, int(math.ceil((y1 - view[2]) / dy)))
    return (slice(r0, max(r1, r0 + 1)), slice(c0, max(c1, c0 + 1))), \
        (x0 + c0 * dx, x0 + max(c1, c0 + 1) * dx, y1 - max(r1, r0 + 1) * dy, y1 - r0 * dy)


def class_index(grid: np.ndarray, levels: list[float]) -> np.ndarray:
    """The class of each value between ``levels`` (below the first: the first class, at or above
    the last edge: the last class), as a classed colour map draws it; -1 where NaN."""
    n = len(levels) - 1
    k = np.clip(np.searchsorted(np.asarray(levels, float), np.nan_to_num(grid, nan=-np.inf), side="right") - 1, 0, n - 1)
    return np.where(np.isfinite(grid), k, -1)


def _ql_map(cv, cell, extent, shade, grid, *, title, label, view, wide, levels=None, cmap="viridis",
            classes=None, outline=None, outline_label="release"):
    """One map of the quicklook in the figure cell ``cell`` (left, top, right, bottom pixels):
    ``grid`` (north-up, NaN = not drawn) classed by ``levels`` with a colour bar named ``label``
    (its units), or by ``classes`` (value -> (name, RGBA)) with a legend, over the hillshade
    (NaN white), ``outline`` as a black line, cropped to ``view``; scale bar and north arrow."""
    from engine import render

    l, t, r, b = cell
    legend_items = None
    if classes is not None:
        keys = sorted(k for k in classes if k > 0)
        legend_items = [(classes[k][0], classes[k][1]) for k in keys]
        lw = max(render.text_size(s, 11)[0] for s, _ in legend_items) + 60
    right = 20 if wide else (lw + 20 if classes is not None else 110)
    bottom = 50 + (70 if wide else 0) + (len(legend_items or []) * 19 if wide and classes is not None else 0)
    aw, ah = (r - l) - 90 - right, (b - t) - 34 - bottom
    vw, vh = view[1] - view[0], view[3] - view[2]
    k = min(aw / vw, ah / vh)
    mw, mh = max(int(vw * k), 10), max(int(vh * k), 10)
    ml = l + 90 + (aw - mw) // 2
    mt = t + 34 + (ah - mh) // 2
    ax = render.Axes(cv, (ml, mt, ml + mw, mt + mh), (view[0], view[1]), (view[2], view[3]))
    (rows, cols), wext = _window(extent, shade.shape if shade is not None else grid.shape, view)
    base = np.full((*(shade if shade is not None else grid)[rows, cols].shape, 3), 255.0)
    if shade is not None:
        s = shade[rows, cols]
        base = np.where(np.isfinite(s)[..., None], (255.0 * (0.25 + 0.75 * np.nan_to_num(s)))[..., None], 255.0)
        base = np.repeat(base, 3, axis=2) if base.shape[2] == 1 else base
    rgb = base
    if grid is not None:
        g = grid[rows, cols]
        if classes is not None:
            lut = np.array([classes[k][1][:3] for k in keys], float)
            idx = np.searchsorted(np.array(keys), np.nan_to_num(g, nan=-1.0))
            draw = np.isfinite(g) & (g > 0) & np.isin(g, keys)
            col, alpha = lut[np.clip(idx, 0, len(keys) - 1)], 0.85
        else:
            lut = render.colours(cmap, len(levels) - 1)
            cls = class_index(g, levels)
            draw, col, alpha = cls >= 0, lut[np.clip(cls, 0, None)], 0.9
        rgb = np.where(draw[..., None], alpha * col + (1 - alpha) * base, base)
    ax.raster(np.clip(np.round(rgb), 0, 255).astype(np.uint8), wext)
    if outline is not None and outline.any():
        ax.outline(outline[rows, cols], wext)
        title = f"{title} (black line: {outline_label})"
    render.scale_bar(ax)
    render.north_arrow(ax)
    ax.frame(title, "easting (m)", "northing (m)")
    if grid is not None and classes is not None:
        ax.legend = [s for s, _ in legend_items]
        where = (ml, mt + mh + 56) if wide else (ml + mw + 14, mt + (mh - (len(keys) + 1) * 19 - 10) // 2)
        render.class_legend(cv, where, legend_items, label)
        ax.colorbar_label = label
    elif grid is not None:
        lut = render.colours(cmap, len(levels) - 1)
        if wide:
            bw = 0.85 * mw
            box = (ml + (mw - bw) / 2, mt + mh + 56, ml + (mw + bw) / 2, mt + mh + 70)
        else:
            bh = 0.85 * mh
            box = (ml + mw + 14, mt + (mh - bh) / 2, ml + mw + 30, mt + (mh + bh) / 2)
        render.colorbar(cv, box, lut, levels, label, horizontal=wide)
        ax.colorbar_label = label
        ax.levels = list(levels)
    return ax


def _ql_front(cv, cell, front, extra):
    """The front against time in the figure cell ``cell``."""
    from engine import render

    ft, fx = (np.asarray(v, float) for v in front)
    series = [("front", ft, fx, False)] + [(k, np.asarray(tt, float), np.asarray(xx, float), True)
                                           for k, (tt, xx) in (extra or {}).items()]
    allt = np.concatenate([s[1] for s in series])
    allx = np.concatenate([s[2] for s in series])
    allt, allx = allt[np.isfinite(allt)], allx[np.isfinite(allx)]
    t0, t1 = (float(allt.min()), float(allt.max())) if allt.size else (0.0, 1.0)
    x0, x1 = (float(allx.min()), float(allx.max())) if allx.size else (0.0, 1.0)
    if t1 <= t0:
        t1 = t0 + 1.0
    if x1 <= x0:
        x0, x1 = x0 - 0.5, x1 + 0.5
    pt, px = 0.05 * (t1 - t0), 0.05 * (x1 - x0)
    l, t, r, b = cell
    ax = render.Axes(cv, (l + 90, t + 34, r - 24, b - 50), (t0 - pt, t1 + pt), (x0 - px, x1 + px))
    _draw_fronts(ax, series, "front against time", "front distance from the runout origin (m)")
    return ax


def _draw_fronts(ax, series, title: str, ylabel: str) -> None:
    """Grid, the fronts ``(name, t, x, dashed)`` in the line colours, frame and legend of a
    front-against-time panel (the 2D quicklook's and the 1D profile's)."""
    from engine import render

    xt, yt = render.nice_ticks(*ax.xlim), render.nice_ticks(*ax.ylim)
    ax.grid(xt, yt)
    for k, (name, tt, xx, dashed) in enumerate(series):
        ax.line(tt, xx, render.LINE_COLOURS[k % len(render.LINE_COLOURS)], dashed=dashed, label=name)
    ax.frame(title, "t (s)", ylabel, xt, yt)
    ax.draw_legend("upper left")


def quicklook_figure(scn, scene, rec, p_max: np.ndarray, classes: np.ndarray | None, front, extra, summary):
    """The figure of ``quicklook.png`` (2D runs), an ``engine.render.Canvas``: peak depth, peak
    speed and peak pressure, or with report.intensity the intensity classes, each over
    hillshade with the release outline, cropped to the reached cells and the release, a colour
    bar (or the classes' legend) with its units, a scale bar and a north arrow; the front
    against time in the fourth panel. Drawn through Pillow (``engine.render``), not the
    plotting library."""
    from engine import render

    ter = scene.terrain
    extent = ter.extent()
    hole = ter.nodata_mask[::-1] if ter.nodata_mask is not None else np.zeros(ter.z.shape, bool)
    z = np.where(hole, np.nan, ter.z[::-1])
    shade = hillshade(z, ter.dx, ter.dy)
    thr = scn.report.front_threshold
    reached = rec.max_depth[::-1] > thr
    release = scene.release_grid[::-1] > 0
    view = crop_extent(extent, z.shape, reached | release)

    def masked(g):
        return np.where(reached & ~hole, g[::-1], np.nan)

    depth = masked(rec.max_depth)
    speed = masked(rec.max_speed)
    press = masked(p_max)
    aspect = (view[3] - view[2]) / max(view[1] - view[0], 1e-9)
    wide = aspect < 0.4  # a strip (a flume): the maps one above the other, colour bars below them
    cols = 1 if wide else 2
    w = 6.2 * cols if cols > 1 else 11.0
    row_h = max(2.6, min(8.0, (w / cols - 2.0) * aspect + 1.2)) + (0.9 if wide else 0.0)
    rows = math.ceil(4 / cols)
    top = 40
    cv = render.Canvas(w * DPI, rows * row_h * DPI + top)
    cw, ch = w * DPI / cols, row_h * DPI
    cells = [(int((k % cols) * cw), int(top + (k // cols) * ch), int((k % cols + 1) * cw), int(top + (k // cols + 1) * ch))
             for k in range(4)]
    common = dict(shade=shade, outline=release, view=view, wide=wide)
    _ql_map(cv, cells[0], extent, grid=depth, title="peak flow depth", label="peak flow depth (m)",
            levels=nice_levels(float(np.nanmax(depth)) if reached.any() else 1.0, start=thr), cmap="Blues", **common)
    _ql_map(cv, cells[1], extent, grid=speed, title="peak speed", label="peak speed (m/s)",
            levels=nice_levels(float(np.nanmax(speed)) if reached.any() else 1.0), cmap="YlOrRd", **common)
    if classes is not None:
        sp = scn.report.intensity
        th = sp.pressure if sp.by == "pressure" else sp.depth
        if sp.by == "pressure":
            names = (f"low, p < {th[0]:g} kPa", f"medium, {th[0]:g} <= p < {th[1]:g} kPa", f"high, p >= {th[1]:g} kPa")
        else:
            hv = sp.depth_speed
            names = (f"low, h < {th[0]:g} m and hv < {hv[0]:g} m2/s",
                     f"medium, h < {th[1]:g} m and hv < {hv[1]:g} m2/s", f"high, h >= {th[1]:g} m or hv >= {hv[1]:g} m2/s")
        cls = {k: (names[k - 1], INTENSITY_CLASSES[k][1]) for k in (1, 2, 3)}
        g = np.where(hole, np.nan, classes[::-1].astype(float))
        _ql_map(cv, cells[2], extent, grid=g, title=f"intensity by {'peak pressure' if sp.by == 'pressure' else 'depth and depth x speed'}",
                label="intensity class", classes=cls, **common)
    else:
        _ql_map(cv, cells[2], extent, grid=press, title="peak pressure rho v^2", label="peak pressure (kPa)",
                levels=nice_levels(float(np.nanmax(press)) if reached.any() else 1.0, fixed=(3.0, 30.0)),
                cmap="magma_r", **common)
    _ql_front(cv, cells[3], front, extra)
    run = summary.get("path", {}) or {}
    along = f", along report.path {run['runout_m']:.0f} m" if run.get("runout_m") is not None else ""
    cv.title(f"{scn.scenario.name}: cells reached (peak depth > {thr:g} m); straight-line runout "
             f"{summary.get('runout_m') or 0:.0f} m{along}")
    return cv


def write_quicklook_map(path, scn, scene, rec, p_max, classes, front, extra, summary) -> None:
    """``quicklook.png`` of a 2D run (``quicklook_figure``)."""
    quicklook_figure(scn, scene, rec, p_max, classes, front, extra, summary).save(path)


def _limits(values, pad: float = 0.05) -> tuple[float, float]:
    v = np.concatenate([np.ravel(np.asarray(a, float)) for a in values])
    v = v[np.isfinite(v)]
    lo, hi = (float(v.min()), float(v.max())) if v.size else (0.0, 1.0)
    if hi <= lo:
        lo, hi = lo - 0.5, hi + 0.5
    return lo - pad * (hi - lo), hi + pad * (hi - lo)


def quicklook_profile_figure(ter, deposit: np.ndarray, front_t, front_x, title: str, extra_fronts: dict | None = None):
    """The figure of a 1D run's ``quicklook.png`` (an ``engine.render.Canvas``): the deposit
    (brown) over the terrain profile (black) against x, and the front position against time
    (the solid and fluid fronts dashed where given)."""
    from engine import render

    xs, _ = ter.cell_centres()
    z = np.asarray(ter.z[0], float)
    top = z + np.asarray(deposit[0], float)
    cv = render.Canvas(11.0 * DPI, 4.2 * DPI)
    split = int(cv.image.width * 1.6 / 2.6)
    h = cv.image.height
    ax1 = render.Axes(cv, (90, 34, split - 30, h - 50), _limits([xs], 0.0), _limits([z, top]))
    xt, yt = render.nice_ticks(*ax1.xlim), render.nice_ticks(*ax1.ylim)
    ax1.fill_between(xs, z, top, render.BROWN, label="deposit")
    ax1.line(xs, z, (0, 0, 0), width=1, label="terrain")
    ax1.frame(title, "x (m)", "elevation (m)", xt, yt)
    ax1.draw_legend("upper right")
    series = [("front", front_t, front_x, False)] + [(k, tt, xx, True) for k, (tt, xx) in (extra_fronts or {}).items()]
    ax2 = render.Axes(cv, (split + 80, 34, cv.image.width - 20, h - 50), _limits([s[1] for s in series]),
                      _limits([s[2] for s in series]))
    _draw_fronts(ax2, series, "", "front position (m)")
    return cv


def write_quicklook_profile(path, ter, deposit, front_t, front_x, title: str, extra_fronts: dict | None = None) -> None:
    """``quicklook.png`` of a 1D run (``quicklook_profile_figure``)."""
    quicklook_profile_figure(ter, deposit, front_t, front_x, title, extra_fronts).save(path)


PROBABILITY_LEVELS = [0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0]


def probability_figure(panels: list[tuple[str, np.ndarray]], extent, shade: np.ndarray | None, title: str):
    """The figure of an ensemble's ``probability.png``: one map per exceedance raster (title,
    north-up fraction of members 0-1; cells no member exceeded are not drawn), classed by
    PROBABILITY_LEVELS over the hillshade of the members' DTM where there is one, cropped to
    the cells any member reached."""
    any_hit = np.zeros(panels[0][1].shape, bool)
    for _, g in panels:
        any_hit |= np.nan_to_num(g) > 0
    view = crop_extent(extent, any_hit.shape, any_hit)
    fig, axes = figure(len(panels), (view[3] - view[2]) / max(view[1] - view[0], 1e-9))
    for ax, (name, g) in zip(axes, panels, strict=True):
        map_panel(ax, extent, shade, np.where(np.nan_to_num(g) > 0, g, np.nan), title=name,
                  label="fraction of members exceeding", levels=PROBABILITY_LEVELS, cmap="plasma_r", view=view,
                  fig=fig)
    fig.suptitle(title, fontsize=11)
    return fig
