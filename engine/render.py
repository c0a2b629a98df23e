"""A small raster renderer for the run's ``quicklook.png``, through Pillow, without the plotting
library (whose import and first figure were 0.8 s of CPU of a 1.8 s tiny run).

It draws what the quicklook needs and nothing else: panels (``Axes``) with a frame, ticks with
plain numbers, axis labels and a title; classed rasters over a hillshade with NaN left white;
a cell-edge outline; lines (solid or dashed) with a legend; a colour bar of classes with its
ticks and label (the units), or a legend of named classes; a scale bar and a north arrow; a
title over the figure. Each ``Axes`` keeps what it drew (``title``, ``xlabel``, ``ylabel``,
``xlim``, ``colorbar_label``, ``legend``) so tests read the content without decoding pixels.

The class colours follow the named colour maps of the plotting library, sampled as the maps
there are (``colours(name, n)``: n colours at 0.1 ... 0.95 of the map): their anchor colours
are kept here (ColorBrewer's nine for ``Blues`` and ``YlOrRd``, 17 samples of ``magma_r`` and
``plasma_r``), interpolated linearly; tests/unit/test_hazard_maps.py compares them with the
plotting library's maps (within 5/255).
"""

from __future__ import annotations

import math

import numpy as np

_ANCHORS = {
    "Blues": "f7fbff deebf7 c6dbef 9ecae1 6baed6 4292c6 2171b5 08519c 08306b",
    "YlOrRd": "ffffcc ffeda0 fed976 feb24c fd8d3c fc4e2a e31a1c bd0026 800026",
    "magma_r": "fcfdbf fde0a1 fec287 fea571 fb8761 f4695c e55064 cf4070 b5367a 9b2e7f 812581 681c81 4f127b "
               "341069 1c1044 090720 000004",
    "plasma_r": "f0f921 f9dd25 fdc328 fdab33 f89441 f07f4f e56b5d d9586a cb4679 bb3488 a82296 9410a2 7d03a8 "
                "6400a7 4b03a1 2f0596 0d0887",
}
# the plotting library's default line colours (tab:blue, tab:orange, tab:green, tab:red)
LINE_COLOURS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40)]
BROWN = (140, 86, 75)  # tab:brown, the 1D deposit


def cmap(name: str, x) -> np.ndarray:
    """RGB (0-255 floats, shape (n, 3)) of the colour map ``name`` at ``x`` in [0, 1]."""
    anchors = np.array([[int(h[i:i + 2], 16) for i in (0, 2, 4)] for h in _ANCHORS[name].split()], float)
    pos = np.linspace(0.0, 1.0, len(anchors))
    x = np.clip(np.atleast_1d(np.asarray(x, float)), 0.0, 1.0)
    return np.stack([np.interp(x, pos, anchors[:, c]) for c in range(3)], axis=1)


def colours(name: str, n: int) -> np.ndarray:
    """``n`` class colours of the map ``name`` (RGB 0-255), as ``engine.maps`` samples a map."""
    return cmap(name, np.linspace(0.1, 0.95, n) if n > 1 else [0.7])


def nice_ticks(lo: float, hi: float, target: int = 5) -> list[float]:
    """Ticks on a 1-2-5 step inside [lo, hi], about ``target`` of them."""
    if not (np.isfinite(lo) and np.isfinite(hi)) or hi <= lo:
        return [lo]
    raw = (hi - lo) / target
    e = 10.0 ** math.floor(math.log10(raw))
    step = next(m * e for m in (1, 2, 2.5, 5, 10) if m * e >= raw)
    first = math.ceil(lo / step - 1e-9) * step
    ticks, v = [], first
    while v <= hi + 1e-9 * step:
        ticks.append(0.0 if abs(v) < 1e-12 * step else v)
        v += step
    return ticks


def tick_text(ticks: list[float]) -> list[str]:
    """Plain numbers, as many decimals as the step needs (no offset, no exponent)."""
    if len(ticks) < 2:
        return [f"{t:g}" for t in ticks]
    step = abs(ticks[1] - ticks[0])
    dec = max(0, -math.floor(math.log10(step) + 1e-9)) if step > 0 else 0
    if step > 0 and abs(round(step * 10 ** dec) - step * 10 ** dec) > 1e-6:
        dec += 1  # a 2.5 step
    return [f"{t:.{dec}f}" for t in ticks]


class Fonts:
    """Pillow's own scalable font (FreeType), by pixel size; its bitmap font where Pillow has no
    FreeType."""

    def __init__(self):
        self._cache: dict[int, object] = {}

    def __call__(self, size: int):
        from PIL import ImageFont

        if size not in self._cache:
            try:
                self._cache[size] = ImageFont.load_default(size=size)
            except (TypeError, ImportError, OSError):  # no FreeType: the fixed bitmap font
                self._cache[size] = ImageFont.load_default()
        return self._cache[size]


FONTS = Fonts()


def text_size(text: str, size: int) -> tuple[int, int]:
    x0, y0, x1, y1 = FONTS(size).getbbox(text)
    return int(x1 - x0), int(y1 - y0)


class Canvas:
    """A white RGB image and the drawing operations the quicklook uses (pixel coordinates)."""

    def __init__(self, width: int, height: int):
        from PIL import Image, ImageDraw

        self.image = Image.new("RGB", (int(width), int(height)), "white")
        self.draw = ImageDraw.Draw(self.image)
        self.axes: list[Axes] = []
        self.suptitle = ""

    def text(self, xy, s: str, size: int = 11, anchor: str = "la", fill=(0, 0, 0), box: bool = False,
             rotate: bool = False) -> None:
        font = FONTS(size)
        if rotate:  # reads bottom to top, centred on xy
            from PIL import Image, ImageDraw

            w, h = text_size(s, size)
            im = Image.new("RGBA", (w + 4, h + 8), (255, 255, 255, 0))
            ImageDraw.Draw(im).text((2, 2), s, font=font, fill=fill)
            im = im.rotate(90, expand=True)
            self.image.paste(im, (int(xy[0] - im.width / 2), int(xy[1] - im.height / 2)), im)
            return
        if box:
            x0, y0, x1, y1 = self.draw.textbbox(xy, s, font=font, anchor=anchor)
            self.draw.rectangle((x0 - 2, y0 - 2, x1 + 2, y1 + 2), fill=(255, 255, 255))
        self.draw.text(xy, s, font=font, anchor=anchor, fill=fill)

    def title(self, s: str, size: int = 17) -> None:
        self.suptitle = s
        self.text((self.image.width / 2, 8), s, size=size, anchor="ma")

    def save(self, path) -> None:
        self.image.save(path, format="PNG", optimize=False, compress_level=6)


def _dashes(pts: np.ndarray, on: float = 7.0, off: float = 4.0):
    """The pieces of a polyline (pixel points) drawn by a dashed line."""
    seg = np.hypot(*np.diff(pts, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return []
    out = []
    a = 0.0
    while a < s[-1]:
        b = min(a + on, s[-1])
        grid = np.concatenate([[a], s[(s > a) & (s < b)], [b]])
        out.append(np.stack([np.interp(grid, s, pts[:, 0]), np.interp(grid, s, pts[:, 1])], axis=1))
        a = b + off
    return out


class Axes:
    """A panel at pixel box ``(left, top, right, bottom)`` of the canvas mapping data ``xlim`` x
    ``ylim`` (y up) onto it."""

    def __init__(self, canvas: Canvas, box, xlim, ylim):
        self.c = canvas
        self.box = tuple(int(round(v)) for v in box)
        self.xlim, self.ylim = (float(xlim[0]), float(xlim[1])), (float(ylim[0]), float(ylim[1]))
        self.title = self.xlabel = self.ylabel = self.colorbar_label = ""
        self.legend: list[str] = []
        canvas.axes.append(self)

    def px(self, x, y):
        """Pixel coordinates of data points."""
        l, t, r, b = self.box
        x0, x1 = self.xlim
        y0, y1 = self.ylim
        return (l + (np.asarray(x, float) - x0) / (x1 - x0) * (r - l),
                b - (np.asarray(y, float) - y0) / (y1 - y0) * (b - t))

    def raster(self, rgb: np.ndarray, extent) -> None:
        """A north-up RGB image (uint8, NaN-free) of data ``extent`` (x0, x1, y0, y1), drawn into
        the panel by nearest neighbour, cropped to its limits."""
        from PIL import Image

        l, t, r, b = self.box
        w, h = r - l, b - t
        ny, nx = rgb.shape[:2]
        ex0, ex1, ey0, ey1 = extent
        xs = self.xlim[0] + (np.arange(w) + 0.5) / w * (self.xlim[1] - self.xlim[0])
        ys = self.ylim[1] - (np.arange(h) + 0.5) / h * (self.ylim[1] - self.ylim[0])
        ci = np.floor((xs - ex0) / (ex1 - ex0) * nx).astype(int)
        ri = np.floor((ey1 - ys) / (ey1 - ey0) * ny).astype(int)
        okc, okr = (ci >= 0) & (ci < nx), (ri >= 0) & (ri < ny)
        out = np.full((h, w, 3), 255, np.uint8)
        sub = rgb[np.clip(ri, 0, ny - 1)][:, np.clip(ci, 0, nx - 1)]
        keep = okr[:, None] & okc[None, :]
        out[keep] = sub[keep]
        self.c.image.paste(Image.fromarray(out, "RGB"), (l, t))

    def outline(self, mask: np.ndarray, extent, width: int = 2) -> None:
        """The edges between cells inside and outside ``mask`` (north-up), as black lines."""
        ny, nx = mask.shape
        ex0, ex1, ey0, ey1 = extent
        dx, dy = (ex1 - ex0) / nx, (ey1 - ey0) / ny
        m = np.pad(mask.astype(bool), 1)
        vi, vj = np.nonzero(m[1:-1, 1:] != m[1:-1, :-1])  # vertical edges: left of column vj
        hi, hj = np.nonzero(m[1:, 1:-1] != m[:-1, 1:-1])  # horizontal edges: above row hi
        xa = np.concatenate([ex0 + vj * dx, ex0 + hj * dx])
        xb = np.concatenate([ex0 + vj * dx, ex0 + (hj + 1) * dx])
        ya = np.concatenate([ey1 - vi * dy, ey1 - hi * dy])
        yb = np.concatenate([ey1 - (vi + 1) * dy, ey1 - hi * dy])
        l, t, r, b = self.box
        (pa, qa), (pb, qb) = self.px(xa, ya), self.px(xb, yb)
        keep = ~((np.maximum(pa, pb) < l) | (np.minimum(pa, pb) > r) | (np.maximum(qa, qb) < t) | (np.minimum(qa, qb) > b))
        draw = self.c.draw
        for seg in np.stack([np.clip(pa, l, r), np.clip(qa, t, b), np.clip(pb, l, r), np.clip(qb, t, b)], axis=1)[keep]:
            draw.line(tuple(float(v) for v in seg), fill=(0, 0, 0), width=width)

    def line(self, x, y, colour=LINE_COLOURS[0], width: int = 2, dashed: bool = False, label: str = "") -> None:
        px, py = self.px(x, y)
        pts = np.stack([px, py], axis=1)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if len(pts) >= 2:
            for piece in (_dashes(pts) if dashed else [pts]):
                self.c.draw.line([tuple(p) for p in piece], fill=tuple(colour), width=width, joint="curve")
        if label:
            self.legend.append(label)
            self._legend_items = getattr(self, "_legend_items", []) + [(label, tuple(colour), dashed)]

    def fill_between(self, x, y0, y1, colour, label: str = "") -> None:
        """The area between the curves y0(x) and y1(x)."""
        xa, ya = self.px(x, y0)
        xb, yb = self.px(x[::-1], np.asarray(y1)[::-1])
        pts = [(float(a), float(b)) for a, b in zip(np.concatenate([xa, xb]), np.concatenate([ya, yb]), strict=True)]
        if len(pts) >= 3:
            self.c.draw.polygon(pts, fill=tuple(colour))
        if label:
            self.legend.append(label)
            self._legend_items = getattr(self, "_legend_items", []) + [(label, tuple(colour), "patch")]

    def grid(self, xticks, yticks) -> None:
        l, t, r, b = self.box
        for v in xticks:
            p = float(self.px(v, self.ylim[0])[0])
            self.c.draw.line((p, t, p, b), fill=(225, 225, 225), width=1)
        for v in yticks:
            q = float(self.px(self.xlim[0], v)[1])
            self.c.draw.line((l, q, r, q), fill=(225, 225, 225), width=1)

    def frame(self, title: str, xlabel: str, ylabel: str, xticks=None, yticks=None, size: int = 11) -> None:
        """Frame, ticks with their numbers, axis labels and title."""
        self.title, self.xlabel, self.ylabel = title, xlabel, ylabel
        l, t, r, b = self.box
        d = self.c.draw
        d.rectangle((l, t, r, b), outline=(0, 0, 0), width=1)
        xt = xticks if xticks is not None else nice_ticks(*self.xlim)
        yt = yticks if yticks is not None else nice_ticks(*self.ylim)
        widest = 0
        for v, s in zip(xt, tick_text(xt), strict=True):
            p = float(self.px(v, self.ylim[0])[0])
            d.line((p, b, p, b + 4), fill=(0, 0, 0))
            self.c.text((p, b + 6), s, size=size, anchor="ma")
        for v, s in zip(yt, tick_text(yt), strict=True):
            q = float(self.px(self.xlim[0], v)[1])
            d.line((l - 4, q, l, q), fill=(0, 0, 0))
            self.c.text((l - 6, q), s, size=size, anchor="rm")
            widest = max(widest, text_size(s, size)[0])
        self.c.text(((l + r) / 2, b + 8 + size + 4), xlabel, size=size + 1, anchor="ma")
        self.c.text((l - 14 - widest - (size + 1) / 2, (t + b) / 2), ylabel, size=size + 1, rotate=True)
        self.c.text(((l + r) / 2, t - 6), title, size=15, anchor="md")

    def draw_legend(self, corner: str = "upper left", size: int = 11) -> None:
        items = getattr(self, "_legend_items", [])
        if not items:
            return
        l, t, r, b = self.box
        w = max(text_size(s, size)[0] for s, _, _ in items) + 44
        h = len(items) * (size + 8) + 8
        x0 = l + 8 if "left" in corner else r - 8 - w
        y0 = t + 8
        self.c.draw.rectangle((x0, y0, x0 + w, y0 + h), fill=(255, 255, 255), outline=(200, 200, 200))
        for k, (s, col, dashed) in enumerate(items):
            y = y0 + 8 + k * (size + 8) + size / 2
            if dashed == "patch":
                self.c.draw.rectangle((x0 + 8, y - size / 2, x0 + 30, y + size / 2), fill=col)
            else:
                pts = np.array([[x0 + 6, y], [x0 + 32, y]])
                for piece in (_dashes(pts, 5, 3) if dashed else [pts]):
                    self.c.draw.line([tuple(p) for p in piece], fill=col, width=2)
            self.c.text((x0 + 38, y), s, size=size, anchor="lm")


def colorbar(c: Canvas, box, rgb: np.ndarray, levels: list[float], label: str, horizontal: bool = False,
             size: int = 11) -> None:
    """Classes ``rgb`` (n, 3) between ``levels`` (n + 1 edges) spaced evenly, the edges' numbers
    and the label (the units) beside them."""
    l, t, r, b = (int(round(v)) for v in box)
    n = len(rgb)
    d = c.draw
    for k in range(n):
        if horizontal:
            a, z = l + (r - l) * k / n, l + (r - l) * (k + 1) / n
            d.rectangle((a, t, z, b), fill=tuple(int(round(v)) for v in rgb[k]))
        else:
            a, z = b - (b - t) * k / n, b - (b - t) * (k + 1) / n
            d.rectangle((l, z, r, a), fill=tuple(int(round(v)) for v in rgb[k]))
    d.rectangle((l, t, r, b), outline=(0, 0, 0), width=1)
    texts = [f"{v:g}" for v in levels]
    widest = max(text_size(s, size)[0] for s in texts)
    for k, s in enumerate(texts):
        if horizontal:
            p = l + (r - l) * k / n
            d.line((p, b, p, b + 4), fill=(0, 0, 0))
            c.text((p, b + 6), s, size=size, anchor="ma")
        else:
            q = b - (b - t) * k / n
            d.line((r, q, r + 4, q), fill=(0, 0, 0))
            c.text((r + 6, q), s, size=size, anchor="lm")
    if horizontal:
        c.text(((l + r) / 2, b + 10 + size), label, size=size + 1, anchor="ma")
    else:
        c.text((r + 14 + widest + (size + 1) / 2, (t + b) / 2), label, size=size + 1, rotate=True)


def class_legend(c: Canvas, xy, items: list[tuple[str, tuple]], title: str, size: int = 11) -> tuple[int, int]:
    """A legend of named classes (label, RGB) at ``xy`` (top left); returns its size."""
    w = max([text_size(s, size)[0] for s, _ in items] + [text_size(title, size + 1)[0]]) + 40
    h = (len(items) + 1) * (size + 8) + 10
    x0, y0 = xy
    c.draw.rectangle((x0, y0, x0 + w, y0 + h), fill=(255, 255, 255), outline=(200, 200, 200))
    c.text((x0 + w / 2, y0 + 6), title, size=size + 1, anchor="ma")
    for k, (s, col) in enumerate(items):
        y = y0 + 10 + (k + 1) * (size + 8)
        c.draw.rectangle((x0 + 8, y - size / 2, x0 + 28, y + size / 2), fill=tuple(int(round(v)) for v in col[:3]),
                         outline=(0, 0, 0))
        c.text((x0 + 34, y), s, size=size, anchor="lm")
    return w, h


def scale_bar(ax: Axes) -> None:
    """A 1-2-5 length at most a quarter of the panel's width, bottom left, its length above it."""
    x0, x1 = ax.xlim
    y0, y1 = ax.ylim
    w = x1 - x0
    e = 10.0 ** math.floor(math.log10(w / 4.0))
    length = max(m * e for m in (1, 2, 5) if m * e <= w / 4.0)
    bx, by = x0 + 0.05 * w, y0 + 0.06 * (y1 - y0)
    (pa, q), (pb, _) = ax.px(bx, by), ax.px(bx + length, by)
    ax.c.draw.line((float(pa), float(q), float(pb), float(q)), fill=(255, 255, 255), width=7)
    ax.c.draw.line((float(pa), float(q), float(pb), float(q)), fill=(0, 0, 0), width=3)
    label = f"{length / 1000:g} km" if length >= 1000 else f"{length:g} m"
    ax.c.text(((float(pa) + float(pb)) / 2, float(q) - 6), label, size=11, anchor="md", box=True)
    ax.scale_bar_m = length


def north_arrow(ax: Axes) -> None:
    """An arrow pointing up (north: the maps are north-up) with an N, top right."""
    l, t, r, b = ax.box
    x, y = r - 0.05 * (r - l), t + 8
    d = ax.c.draw
    d.polygon([(x, y), (x - 8, y + 14), (x - 3, y + 14), (x - 3, y + 26), (x + 3, y + 26), (x + 3, y + 14),
               (x + 8, y + 14)], fill=(0, 0, 0), outline=(255, 255, 255))
    ax.c.text((x, y + 30), "N", size=13, anchor="ma", box=True)
