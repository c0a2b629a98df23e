"""Maps a reviewer can read: classed rasters over hillshade with the release outline, a scale bar,
a north arrow and a legend with units, nodata masked (``quicklook.png`` of a run,
``probability.png`` of an ensemble).

Arrays here are north-up (row 0 = largest y, as the files), with an extent
``(x0, x1, y0, y1)`` of the cells' outer edges. The object API with the Agg canvas, no pyplot
(its import costs ~0.5 s a process).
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


def quicklook_figure(scn, scene, rec, p_max: np.ndarray, classes: np.ndarray | None, front, extra, summary):
    """The figure of ``quicklook.png`` (2D runs): peak depth, peak speed and peak pressure, or
    with report.intensity the intensity classes, each over hillshade with the release outline,
    cropped to the reached cells and the release; the front against time in the fourth panel."""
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
    fig, axes = figure(4, (view[3] - view[2]) / max(view[1] - view[0], 1e-9))
    common = dict(shade=shade, outline=release, view=view, fig=fig)
    map_panel(axes[0], extent, grid=depth, title="peak flow depth", label="peak flow depth (m)",
              levels=nice_levels(float(np.nanmax(depth)) if reached.any() else 1.0, start=thr),
              cmap="Blues", **common)
    map_panel(axes[1], extent, grid=speed, title="peak speed", label="peak speed (m/s)",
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
        map_panel(axes[2], extent, grid=g, title=f"intensity by {'peak pressure' if sp.by == 'pressure' else 'depth and depth x speed'}",
                  label="intensity class", classes=cls, **common)
    else:
        map_panel(axes[2], extent, grid=press, title="peak pressure rho v^2", label="peak pressure (kPa)",
                  levels=nice_levels(float(np.nanmax(press)) if reached.any() else 1.0, fixed=(3.0, 30.0)),
                  cmap="magma_r", **common)
    _front_panel(axes[3], front, extra)
    run = summary.get("path", {}) or {}
    along = f", along report.path {run['runout_m']:.0f} m" if run.get("runout_m") is not None else ""
    fig.suptitle(f"{scn.scenario.name}: cells reached (peak depth > {thr:g} m); straight-line runout "
                 f"{summary.get('runout_m') or 0:.0f} m{along}", fontsize=11)
    return fig


def write_quicklook_map(path, scn, scene, rec, p_max, classes, front, extra, summary) -> None:
    """``quicklook.png`` of a 2D run (``quicklook_figure``)."""
    quicklook_figure(scn, scene, rec, p_max, classes, front, extra, summary).savefig(path, dpi=110)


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
