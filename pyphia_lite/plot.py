"""Plots with matplotlib: profiles, fields of particles and cells, meshes, ownership.

Every function takes ``ax=None`` (a new figure then, sized to the domain) and
returns the ``Axes``; every one labels its axes and colour bar with the quantity
and its unit (``units="SI"`` or ``"nondimensional"``, shown as ``[-]``), and
colours by robust limits (:func:`robust_limits`: a few extreme elements do not
wash out the rest; the colour bar's arrows say that some lie beyond).  They work
on a live simulation's sets and on loaded snapshots alike (``io.load(path)[-1]
["particles"]``: any structured array with ``coords``).  matplotlib is imported
only here, never by ``import pyphia_lite``.
"""

import numpy as np

#: the unit of each kind of quantity, per unit system
UNITS = {
    "SI": {"length": "m", "time": "s", "density": "kg/m³", "pressure": "Pa",
           "velocity": "m/s", "energy": "J/kg", "mass": "kg", "stress": "Pa", "strain": "-",
           "rate": "1/s", "count": "-"},
    "nondimensional": {},  # everything "-"
}

#: field -> (label, kind of quantity); a vector field's label is its magnitude's
QUANTITIES = {
    "density": ("density ρ", "density"),
    "pressure": ("pressure p", "pressure"),
    "velocity": ("|v|", "velocity"),
    "energy": ("specific internal energy e", "energy"),
    "sound_speed": ("sound speed c", "velocity"),
    "plastic_strain": ("equivalent plastic strain", "strain"),
    "mass": ("mass m", "mass"),
    "coords": ("|x|", "length"),
    "smoothing_length": ("smoothing length h", "length"),
    "stress": ("|σ|", "stress"),
    "stress_dev": ("|s|", "stress"),
    "acceleration": ("|a|", "rate"),
    "rank": ("rank", "count"),
}


def unit(kind, units="nondimensional"):
    """The unit of a kind of quantity (``"length"`` -> ``"m"``), ``"-"`` when none."""
    return UNITS.get(units or "nondimensional", {}).get(kind, "-")


def quantity_label(field, units="nondimensional"):
    """``"density"`` -> ``"density ρ [kg/m³]"``; ``"|velocity|"`` -> ``"|v| [m/s]"``;
    ``"velocity.x"`` -> ``"v_x [m/s]"``; unknown fields keep their name."""
    name, comp = field.strip("|"), None
    if "." in name:
        name, comp = name.split(".", 1)
    label, kind = QUANTITIES.get(name, (name.replace("_", " "), None))
    if comp is not None:
        symbol = label.strip("|").split()[-1] if label.startswith("|") else name
        label = f"{symbol}_{comp}"
        if name == "coords":
            label = comp
    return f"{label} [{unit(kind, units)}]"


def axis_label(axis, units="nondimensional", name=None):
    """``"x [m]"`` (``name`` replaces the axis letter: ``"r"`` in axisymmetry)."""
    return f"{name or axis} [{unit('length', units)}]"


_PREFIXES = ((1e-9, "ns"), (1e-6, "µs"), (1e-3, "ms"), (1.0, "s"))


def time_text(t, units="nondimensional"):
    """``"t = 0.1"``; in SI ``"t = 80 µs"`` (the prefix that keeps 1 <= value < 1000)."""
    if units != "SI":
        return f"t = {t:.4g}"
    if t == 0:
        return "t = 0 s"
    scale, name = next(((s, n) for s, n in _PREFIXES if abs(t) < 1000 * s), (1.0, "s"))
    return f"t = {t / scale:.4g} {name}"


def robust_limits(c, lower=1.0, upper=99.0):
    """Colour limits that a few extreme values do not set: the ``lower``/``upper``
    percentiles widened by their spread on either side, within the data's range.

    Returns ``(vmin, vmax, extend)`` with ``extend`` the colour bar's arrows
    (``"neither"``, ``"min"``, ``"max"``, ``"both"``): an arrow says that some
    values lie beyond the colours.  A few elements of extreme plastic strain are
    clipped; a Sedov shell's peak (a few per cent of the particles, far from the
    rest only by its height) is kept."""
    c = np.asarray(c, dtype=float)
    c = c[np.isfinite(c)]
    if c.size == 0:
        return 0.0, 1.0, "neither"
    lo, hi = np.percentile(c, [lower, upper])
    span = hi - lo
    cmin, cmax = float(c.min()), float(c.max())
    vmin, vmax = max(cmin, lo - span), min(cmax, hi + span)
    if vmax <= vmin:
        vmin, vmax = cmin, cmax
    if vmax <= vmin:
        vmin, vmax = vmin - 0.5 * max(abs(vmin), 1.0), vmax + 0.5 * max(abs(vmax), 1.0)
    extend = {(False, False): "neither", (True, False): "min", (False, True): "max",
              (True, True): "both"}[(cmin < vmin, cmax > vmax)]
    return vmin, vmax, extend


def _pyplot():
    """pyplot with the backend matplotlib chooses (Jupyter's inline one, a window, or
    off-screen Agg where there is no display); never forced here."""
    import matplotlib.pyplot as plt

    return plt


#: the thinnest map drawn to scale (height / width, or width / height): a thinner domain
#: (a plate, a slab) is stretched across, and its axis label says by how much
MIN_ASPECT = 0.15


def drawn_aspect(aspect):
    """The height / width a map of data ``aspect`` is drawn with."""
    return float(np.clip(aspect, MIN_ASPECT, 1.0 / MIN_ASPECT))


def _to_scale(ax, extent, names, units):
    """Equal scales on both axes within :data:`MIN_ASPECT`, else the thin direction
    stretched; the axis labels with units (and the stretch, where there is one)."""
    a = _aspect(extent)
    if not (np.isfinite(a) and a > 0):  # elements on a line (or one element): no scale
        ax.set_xlabel(axis_label(names[0], units))
        ax.set_ylabel(axis_label(names[1], units))
        return
    k = drawn_aspect(a) / a
    ax.set_aspect(k)
    xs = f" (×{1 / k:.2g})" if k < 1.0 - 1e-9 else ""
    ys = f" (×{k:.2g})" if k > 1.0 + 1e-9 else ""
    ax.set_xlabel(axis_label(names[0] + xs, units))
    ax.set_ylabel(axis_label(names[1] + ys, units))
    if drawn_aspect(a) > 1.5:  # a narrow map: fewer ticks along x, so they do not collide
        ax.locator_params(axis="x", nbins=3)


def figure_size(aspect=None, panels=1):
    """A figure size for ``panels`` side by side of data ``aspect`` (height / width;
    None: a profile): a wide domain gets a low figure with its colour bar below, a
    tall one a narrow figure, so that no picture is half white."""
    if aspect is None:
        return (6.0 * panels, 4.2)
    aspect = drawn_aspect(aspect)
    if aspect < 0.5 and panels == 1:  # colour bar below
        return (8.0, float(np.clip(6.6 * aspect + 2.1, 2.2, 6.0)))
    height = float(np.clip(4.4 * aspect + 1.3, 3.0, 7.5))
    width = (height - 1.3) / aspect + 2.0  # axes, its labels and the colour bar
    return (float(np.clip(width, 3.0, 7.0)) * panels, height)


def _figure(figsize, n=1):
    """A figure of ``n`` axes side by side with constrained layout (colour bars,
    titles and equal-aspect maps placed without overlap)."""
    fig, axes = _pyplot().subplots(1, n, figsize=figsize, layout="constrained")
    return fig, list(np.atleast_1d(axes))


def _axes(ax, aspect=None):
    if ax is None:
        _, (ax,) = _figure(figure_size(aspect))
    return ax


def panels(n, aspect=None):
    """A figure of ``n`` axes side by side, sized for maps of ``aspect``: (fig, axes)."""
    return _figure(figure_size(aspect, n), n)


def _displayed_aspect(ax):
    """Height / width of the data box as drawn (None where the aspect is free)."""
    k = ax.get_aspect()
    if k == "auto":
        return None
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    return float(k) * abs(y1 - y0) / abs(x1 - x0) if x1 != x0 else None


def add_colorbar(ax, mappable, label, extend="neither"):
    """A labelled colour bar beside ``ax`` (below it when the map is wide and low)."""
    shown = _displayed_aspect(ax)
    wide = shown is not None and shown < 0.5
    return ax.figure.colorbar(mappable, ax=ax, label=label, extend=extend,
                              location="bottom" if wide else "right",
                              shrink=0.6 if wide else 0.9)


def wrap_title(text, width_inches, fontsize=10.0):
    """``text`` broken at its `` · `` separators into lines that fit ``width_inches``."""
    chars = max(20, int(width_inches * 72.0 / (0.55 * fontsize)))
    lines = []
    for part in text.split(" · "):
        if lines and len(lines[-1]) + 3 + len(part) <= chars:
            lines[-1] += " · " + part
        else:
            lines.append(part)
    return "\n".join(lines)


def _drawn_width(ax):
    """The width (inches) an ``Axes`` will have once an equal aspect shrinks it."""
    fig = ax.figure
    box = ax.get_position()
    w, h = box.width * fig.get_figwidth(), box.height * fig.get_figheight()
    shown = _displayed_aspect(ax)
    return min(w, h / shown) if shown else w


def set_title(target, text):
    """Title an ``Axes`` (or a Figure: its suptitle), wrapped to fit above it."""
    if hasattr(target, "set_title"):
        width = max(_drawn_width(target) * 1.15, 2.6)
        return target.set_title(wrap_title(text, width), fontsize="medium")
    return target.suptitle(wrap_title(text, target.get_figwidth()), fontsize="medium")


def values(array, field):
    """A plottable 1-D array for ``field`` (``"velocity.x"``, ``"|velocity|"``, ``"density"``)."""
    if field.startswith("|") and field.endswith("|"):
        name = field[1:-1]
        return np.sqrt(sum(array[name][c] ** 2 for c in array.dtype[name].names))
    if "." in field:
        name, comp = field.split(".", 1)
        return np.asarray(array[name][comp])
    dt = array.dtype[field]
    if dt.names == ("value",):
        return np.asarray(array[field]["value"])
    if dt.names:
        return np.sqrt(sum(array[field][c] ** 2 for c in dt.names))
    return np.asarray(array[field])


def _data(storage):
    return storage if isinstance(storage, np.ndarray) else storage.data


def profile(storage, field, *, axis="x", ax=None, exact=None, label=None, units=None,
            title=None, exact_label="exact", **style):
    """Field against one coordinate (a 1-D profile); ``exact=(x, f)`` adds a line."""
    ax = _axes(ax)
    a = _data(storage)
    x = a["coords"][axis]
    order = np.argsort(x, kind="stable")
    ax.plot(x[order], values(a, field)[order], ".", ms=3, label=label or field, **style)
    if exact is not None:
        ax.plot(exact[0], exact[1], "k-", lw=1, label=exact_label)
        ax.legend(fontsize="small")
    ax.set_xlabel(axis_label(axis, units))
    ax.set_ylabel(quantity_label(field, units))
    if title:
        set_title(ax, title)
    return ax


def radial_profile(storage, field, *, centre=None, ax=None, exact=None, units=None,
                   title=None, exact_label="exact", s=None):
    """``field`` of every element against its distance from ``centre`` (default the
    origin), with ``exact=(r, f)`` as a line: a blast or an implosion at a glance."""
    ax = _axes(ax)
    a = _data(storage)
    names = a.dtype["coords"].names
    c = np.zeros(len(names)) if centre is None else np.asarray(centre, dtype=float)
    r = np.sqrt(sum((a["coords"][n] - c[k]) ** 2 for k, n in enumerate(names)))
    s = s if s is not None else float(np.clip(3000.0 / max(len(a), 1), 0.5, 6.0))
    ax.scatter(r, values(a, field), s=s, c="C0", lw=0, alpha=0.6, label="elements")
    if exact is not None:
        ax.plot(exact[0], exact[1], "k-", lw=1.2, label=exact_label)
    ax.legend(fontsize="small", markerscale=3)
    ax.set_xlabel(axis_label("r", units))
    ax.set_ylabel(quantity_label(field, units))
    if title:
        set_title(ax, title)
    return ax


def riemann_exact(solution, time, field, lower, upper, n=2001):
    """``(x, f)`` of the exact Riemann solution for ``profile(..., exact=)``, or None
    (no solution, t = 0, or a field the solution does not give)."""
    k = {"density": 0, "velocity": 1, "velocity.x": 1, "pressure": 2}.get(field)
    if solution is None or time <= 0 or k is None:
        return None
    x = np.linspace(lower, upper, n)
    return x, solution.sample(x, time)[k]


def exact_label(sim):
    """The legend entry of ``sim.exact_solution``: its ``label``, or that of a Riemann
    problem."""
    return getattr(getattr(sim, "exact_solution", None), "label", "exact Riemann solution")


def radial_exact(solution, time, field, r_max, n=2001):
    """``(r, f)`` of a radial solution (``solution.profile(r, t) -> (rho, u, p)``, as
    :class:`~pyphia_lite.exact.sedov.SedovSolution`) for ``radial_profile(exact=)``."""
    k = {"density": 0, "|velocity|": 1, "velocity": 1, "pressure": 2}.get(field)
    if solution is None or time <= 0 or k is None:
        return None
    r = np.linspace(0.0, r_max, n)
    f = np.asarray(solution.profile(r, time)[k], dtype=float)
    return r, np.abs(f) if k == 1 else f


def _extent(a, axes=("x", "y")):
    x, y = a["coords"][axes[0]], a["coords"][axes[1]]
    if len(x) == 0:
        return 0.0, 1.0, 0.0, 1.0
    return float(x.min()), float(x.max()), float(y.min()), float(y.max())


def _aspect(extent):
    x0, x1, y0, y1 = extent
    return (y1 - y0) / (x1 - x0) if x1 > x0 else 1.0


def scatter(storage, field, *, ax=None, cmap="viridis", s=None, colorbar=True, units=None,
            title=None, axes=("x", "y"), names=None, **style):
    """2-D scatter of elements (``axes`` of ``coords``) coloured by ``field``."""
    a = _data(storage)
    extent = _extent(a, axes)
    ax = _axes(ax, _aspect(extent))
    c = values(a, field)
    vmin, vmax, extend = robust_limits(c)
    s = s if s is not None else max(1.0, 4000.0 / max(len(a), 1))
    sc = ax.scatter(a["coords"][axes[0]], a["coords"][axes[1]], c=c, s=s, cmap=cmap, lw=0,
                    vmin=style.pop("vmin", vmin), vmax=style.pop("vmax", vmax), **style)
    _to_scale(ax, extent, names or axes, units)
    if colorbar:
        add_colorbar(ax, sc, quantity_label(field, units), extend)
    if title:
        set_title(ax, title)
    return ax


def image(img, extent, field, *, ax=None, cmap="viridis", units=None, title=None, **style):
    """A field on a uniform grid (``img[j, i]``, y rows) over ``extent`` (x0, x1, y0, y1)."""
    ax = _axes(ax, _aspect(extent))
    vmin, vmax, extend = robust_limits(img)
    im = ax.imshow(img, origin="lower", extent=extent, cmap=cmap,
                   vmin=style.pop("vmin", vmin), vmax=style.pop("vmax", vmax), **style)
    _to_scale(ax, extent, ("x", "y"), units)
    add_colorbar(ax, im, quantity_label(field, units), extend)
    if title:
        set_title(ax, title)
    return ax


def mesh_field(points, triangles, c, field, *, ax=None, cmap="viridis", units=None,
               title=None, names=("x", "y"), edges=True, mirror=False):
    """Triangles of a mesh (``points`` (n, 2), ``triangles`` (m, 3)) coloured by the
    element values ``c`` of ``field``; ``mirror``: also their image at -x (the whole
    section of an axisymmetric body drawn in its (r, z) half-plane)."""
    points, triangles, c = np.asarray(points), np.asarray(triangles), np.asarray(c)
    if mirror:
        image = points * np.array([-1.0, 1.0])
        points = np.concatenate([points, image])
        triangles = np.concatenate([triangles, triangles + len(image)])
        c = np.concatenate([c, c])
    extent = (points[:, 0].min(), points[:, 0].max(), points[:, 1].min(), points[:, 1].max())
    ax = _axes(ax, _aspect(extent))
    vmin, vmax, extend = robust_limits(c)
    art = ax.tripcolor(points[:, 0], points[:, 1], triangles, facecolors=c,
                       cmap=cmap, vmin=vmin, vmax=vmax,
                       edgecolors="k" if edges else "none", linewidth=0.1)
    _to_scale(ax, extent, names, units)
    add_colorbar(ax, art, quantity_label(field, units), extend)
    if title:
        set_title(ax, title)
    return ax


def auto(storage, *, ax=None, title=None, units=None):
    """A sensible default picture of a set: a profile in 1D, a scatter in 2D/3D."""
    a = _data(storage)
    names = a.dtype.names
    field = next((f for f in ("density", "pressure", "velocity") if f in names), None)
    dim = len(a.dtype["coords"].names)
    if dim == 1:
        return profile(a, field or "coords.x", ax=ax, units=units, title=title)
    return scatter(a, field or "coords.x", ax=ax, units=units, title=title)


def save(sim_or_ax, path, *, dpi=120):
    """Save a simulation's picture (``sim.picture()``), a Figure or an ``Axes``' figure
    to ``path`` (its folder is created)."""
    from pathlib import Path

    if hasattr(sim_or_ax, "picture") and hasattr(sim_or_ax, "sets"):
        fig = sim_or_ax.picture()
    else:
        fig = getattr(sim_or_ax, "figure", sim_or_ax)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    _pyplot().close(fig)
    return path


def save_animation(figures, path, *, fps=4, dpi=100):
    """Write ``figures`` as the frames of an animated GIF through matplotlib's
    ``PillowWriter`` (Pillow comes with matplotlib); its folder is created.

    Parameters
    ----------
    figures : iterable of Figure or Axes
        The frames in order, each drawn as :func:`save` would draw it (``sim.picture()``
        of each snapshot, :func:`pyphia_lite.restart.replay`); each is grabbed at the
        first one's size and closed, so a long run holds one figure at a time.
    path : str or Path
        The ``.gif`` file.
    fps : float
        Frames per second of the animation.
    dpi : float
        Resolution of every frame.

    Returns
    -------
    int
        The number of frames written.
    """
    from pathlib import Path

    from matplotlib.animation import PillowWriter

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    writer, size, count = PillowWriter(fps=fps), None, 0
    for frame in figures:
        fig = getattr(frame, "figure", frame)
        if size is None:
            size = fig.get_size_inches()
            writer.setup(fig, str(path), dpi=dpi)
        else:  # the writer grabs its ``fig``: this frame's, at the first one's size
            fig.set_size_inches(size)
            writer.fig = fig
        if fig.get_layout_engine() is None:
            fig.tight_layout()
        writer.grab_frame()
        _pyplot().close(fig)
        count += 1
    if count == 0:
        raise ValueError(f"{path}: no frames to animate")
    writer.finish()
    return count


# ---- parallel ownership (MPI layer) ------------------------------------------------
def ownership(array, generators=None, *, ax=None, title=None, s=None, units=None,
              legend=True):
    """Elements coloured by their owning rank (field ``rank``), generators as stars,
    with a legend (one entry per rank up to 10, and the generators).

    ``array`` is a gathered snapshot of a parallel run (or any structured array
    with ``coords`` and an integer ``rank`` field); ``generators`` the ``(P, dim)``
    Voronoi generators (the snapshot attribute ``generators``).
    """
    from matplotlib.lines import Line2D

    a = _data(array)
    ranks = np.asarray(a["rank"])
    P = int(ranks.max()) + 1 if len(ranks) else 1
    if generators is not None:
        P = max(P, len(np.asarray(generators)))
    x = a["coords"]["x"]
    y = a["coords"]["y"] if "y" in a.dtype["coords"].names else np.zeros_like(x)
    extent = (x.min(), x.max(), y.min(), y.max()) if len(x) else (0, 1, 0, 1)
    ax = _axes(ax, _aspect(extent) if extent[3] > extent[2] else 0.3)
    ncol = 10 if P <= 10 else 20
    cmap = "tab10" if P <= 10 else "tab20"
    colours = _pyplot().get_cmap(cmap)
    s = s if s is not None else max(1.0, 3000.0 / max(len(a), 1))
    ax.scatter(x, y, c=ranks, s=s, cmap=cmap, vmin=-0.5, vmax=ncol - 0.5, lw=0)
    handles = [Line2D([], [], ls="", marker="o", color=colours(k % ncol),
                      label=f"rank {k}") for k in range(min(P, 10))]
    if generators is not None:
        g = np.asarray(generators).reshape(P, -1)
        gy = g[:, 1] if g.shape[1] > 1 else np.zeros(len(g))
        ax.scatter(g[:, 0], gy, c=np.arange(len(g)), cmap=cmap, marker="*", s=220,
                   edgecolors="k", linewidths=1.0, vmin=-0.5, vmax=ncol - 0.5)
        handles.append(Line2D([], [], ls="", marker="*", ms=12, mfc="w", mec="k",
                              label="generators"))
    _to_scale(ax, extent if extent[3] > extent[2] else (extent[0], extent[1], -0.1, 0.1),
              ("x", "y"), units)
    if legend:
        ax.legend(handles=handles, fontsize="x-small", loc="upper left",
                  bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                  title=f"{P} ranks" if P > 10 else None)
    set_title(ax, title or f"ownership of {P} ranks")
    return ax


# ---- materials (coupling) ---------------------------------------------------------------
#: the colours of materials 0, 1, 2, ... (a mixed cell mixes them by its volume fractions)
MATERIAL_COLOURS = ((0.80, 0.85, 0.95), (0.75, 0.20, 0.15), (0.95, 0.70, 0.10),
                    (0.20, 0.55, 0.30), (0.45, 0.30, 0.65), (0.30, 0.30, 0.30))


def materials(array, names=None, *, ax=None, title=None, s=None, units=None):
    """Elements coloured by material, in 2D: cells with ``fraction`` as an image of the
    fraction-weighted colours (uniform square cells), particles with an integer
    ``material`` field as dots; a legend names the materials, the axes are labelled with
    their unit (``units``)."""
    a = _data(array)
    x, y = a["coords"]["x"], a["coords"]["y"]
    cols = np.array(MATERIAL_COLOURS)
    if "fraction" in a.dtype.names:
        h = float(a["size"]["value"].min())
        extent = (x.min() - h / 2, x.max() + h / 2, y.min() - h / 2, y.max() + h / 2)
    else:
        extent = _extent(a)
    ax = _axes(ax, _aspect(extent))
    if "fraction" in a.dtype.names:
        names = list(names or a.dtype["fraction"].names)
        frac = np.stack([a["fraction"][m] for m in a.dtype["fraction"].names], axis=1)
        rgb = frac @ cols[np.arange(frac.shape[1]) % len(cols)]
        i = np.rint((x - x.min()) / h).astype(int)
        j = np.rint((y - y.min()) / h).astype(int)
        img = np.ones((j.max() + 1, i.max() + 1, 3))
        img[j, i] = np.clip(rgb, 0.0, 1.0)
        ax.imshow(img, origin="lower", interpolation="nearest", extent=extent)
    else:
        k = np.asarray(a["material"]) if "material" in a.dtype.names else np.zeros(len(a), int)
        names = list(names or [f"material {m}" for m in range(int(k.max(initial=0)) + 1)])
        s = s if s is not None else float(np.clip(30000.0 / max(len(a), 1), 0.3, 20.0))
        ax.scatter(x, y, c=cols[k % len(cols)], s=s, lw=0)
    from matplotlib.patches import Patch

    ax.legend(handles=[Patch(color=cols[m % len(cols)], label=n) for m, n in enumerate(names)],
              loc="upper right", fontsize=7)
    _to_scale(ax, extent, ("x", "y"), units)
    if title:
        set_title(ax, title)
    return ax
