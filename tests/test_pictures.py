"""Every scene's picture is readable: axis labels with units (the SI scenes in SI), the
method, the resolution and the time in the title, labelled colour bars, little white
space; the reference solution drawn where one exists; robust colour limits.

Each registered scene is rendered at a tiny size (``TINY`` makes the known ones quick;
a scene not listed there runs its defaults for a few steps), so a new scene cannot
ship an unlabelled picture.
"""

import io

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

from pyphia_lite import plot, scenes  # noqa: E402
from pyphia_lite.io import load  # noqa: E402
from pyphia_lite.scenes import _costs  # noqa: E402

#: small versions of the scenes (the picture, not the physics, is tested)
TINY = {
    "ballistic": dict(n=50, t_end=0.05), "clustered": dict(n=300, t_end=0.02),
    "riemann/sph": dict(n=100, t_end=0.05), "riemann/fvm": dict(n=50, t_end=0.05),
    "sedov/sph": dict(n=16, t_end=0.01), "sedov/fvm": dict(n=16, t_end=0.01),
    "quadrants/fvm": dict(n=16, t_end=0.05), "interface/fvm": dict(n=30, periods=0.1),
    "water_air/fvm": dict(n=50, t_end=60e-6), "shock_bubble/fvm": dict(ny=8, t_end=0.05),
    "rings": dict(dx=0.3, t_end=2.0), "plate": dict(ny=3, t_end=1e-3),
    "taylor_bar/fem": dict(n=2, t_end=2e-6), "elastic_wave/fem": dict(nx=60, t_end=5e-6),
    "noh/fem": dict(n=10, t_end=0.1), "dustybox": dict(n=10, cloud=0.3, t_end=0.02),
}
ALL = [(name, method) for name in scenes.names() for method in scenes.entries(name)]
IDS = [_costs.key(n, m) for n, m in ALL]


def tiny_run(name, method):
    key = _costs.key(name, method)
    params = dict(TINY.get(key, {}))
    if method is not None:
        params["method"] = method
    sim = scenes.create(name, **params)
    sim.run(max_steps=None if key in TINY else 3)
    return sim


def is_colorbar(ax):
    return ax.get_label() == "<colorbar>"


def colorbar_label(cax):
    return cax.get_ylabel() or cax.get_xlabel()


def check_labelled(fig, sim):
    """Every axes labelled with units, the title saying method, resolution and time."""
    fig.canvas.draw()  # the layout as it is saved
    title = fig.get_suptitle() + " " + " ".join(a.get_title() for a in fig.axes)
    flat = " ".join(title.split())
    for part in (sim.scene, sim.method_label, sim.resolution(), "t = "):
        assert part in flat, (part, flat)
    plots = [a for a in fig.axes if not is_colorbar(a)]
    assert plots
    length_unit = "[m]" if sim.units == "SI" else "[-]"
    for ax in plots:
        xl, yl = ax.get_xlabel(), ax.get_ylabel()
        assert xl.endswith(length_unit), (xl, sim.units)
        assert yl.endswith("]") and "[" in yl, yl
        assert ax.get_title(), "every panel has a title"
    for cax in filter(is_colorbar, fig.axes):
        label = colorbar_label(cax)
        assert label and label.endswith("]"), label
        if sim.units == "SI":
            assert not label.endswith("[-]") or "strain" in label, label
    # the data panels fill the figure: no half-white pictures of long thin domains
    area = sum(a.get_position().width * a.get_position().height for a in plots)
    assert area > 0.3, f"{sim.scene}: the axes cover {area:.2f} of the figure"
    return title


@pytest.mark.parametrize("name,method", ALL, ids=IDS)
def test_every_scene_picture_is_labelled(name, method):
    sim = tiny_run(name, method)
    fig = sim.picture()
    try:
        check_labelled(fig, sim)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=30)  # it renders
        assert buf.getvalue()[:4] == b"\x89PNG"
    finally:
        plot._pyplot().close(fig)


def test_sedov_is_drawn_against_the_self_similar_profile():
    for method in ("sph", "fvm"):
        sim = tiny_run("sedov", method)
        fig = sim.picture()
        radial = [a for a in fig.axes if a.get_xlabel().startswith("r ")]
        assert len(radial) == 1
        lines = radial[0].get_lines()
        legend = [t.get_text() for t in radial[0].get_legend().get_texts()]
        assert any("self-similar" in t for t in legend)
        r, rho = lines[0].get_data()
        shock = r[np.argmax(rho)]  # the exact profile peaks at the shock radius
        assert shock == pytest.approx(float(sim.exact_radial.shock_radius(sim.time)), rel=2e-3)
        plot._pyplot().close(fig)


@pytest.mark.parametrize("name,method", [("riemann", "sph"), ("riemann", "fvm"),
                                         ("water_air", "fvm")])
def test_shock_tubes_are_drawn_against_the_exact_riemann_solution(name, method):
    sim = tiny_run(name, method)
    ax = sim.plot()
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "exact Riemann solution" in labels
    x, rho = ax.get_lines()[-1].get_data()
    expected = sim.exact_solution.sample(x, sim.time)[0]
    np.testing.assert_allclose(rho, expected)
    plot._pyplot().close(ax.figure)


def test_robust_limits_ignore_a_few_extreme_elements():
    rng = np.random.default_rng(3)
    strain = np.concatenate([rng.uniform(0.0, 0.4, 2000), [3.0, 5.0, 8.0]])
    vmin, vmax, extend = plot.robust_limits(strain)
    assert vmin == pytest.approx(strain.min()) and 0.4 < vmax < 1.2 and extend == "max"
    # a Sedov shell: a few per cent of the elements far above the rest keep their colours
    rho = np.concatenate([np.ones(1900), np.linspace(1.0, 4.0, 100)])
    assert plot.robust_limits(rho) == (1.0, 4.0, "neither")
    assert plot.robust_limits(np.full(5, 2.0))[0] < 2.0 < plot.robust_limits(np.full(5, 2.0))[1]


def test_labels_name_the_quantity_and_its_unit():
    assert plot.quantity_label("density", "SI") == "density ρ [kg/m³]"
    assert plot.quantity_label("|velocity|", "SI") == "|v| [m/s]"
    assert plot.quantity_label("velocity", "nondimensional") == "|v| [-]"
    assert plot.quantity_label("velocity.y", "SI") == "v_y [m/s]"
    assert plot.quantity_label("plastic_strain", "SI") == "equivalent plastic strain [-]"
    assert plot.time_text(8e-5, "SI") == "t = 80 µs" and plot.time_text(0.2) == "t = 0.2"


def test_ownership_picture_has_title_legend_and_labels():
    n = 400
    rng = np.random.default_rng(0)
    a = np.zeros(n, dtype=[("coords", [("x", "f8"), ("y", "f8")]), ("rank", "i8")])
    a["coords"]["x"], a["coords"]["y"] = rng.random(n), rng.random(n)
    g = np.array([[0.25, 0.5], [0.75, 0.5]])
    a["rank"] = (a["coords"]["x"] > 0.5).astype(int)
    ax = plot.ownership(a, g)
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert texts == ["rank 0", "rank 1", "generators"]
    assert ax.get_title() == "ownership of 2 ranks"
    assert ax.get_xlabel() == "x [-]" and ax.get_ylabel() == "y [-]"
    plot._pyplot().close(ax.figure)


def test_plot_works_on_loaded_snapshots(tmp_path):
    sim = scenes.riemann(method="fvm", n=40, t_end=0.05)
    sim.run(out=tmp_path / "r.h5", snapshots=2)
    with load(tmp_path / "r.h5") as run:
        cells = run[-1]["cells"]
        ax = plot.profile(cells, "density")
        assert ax.get_xlabel() == "x [-]" and ax.get_ylabel() == "density ρ [-]"
        ax2 = plot.auto(run[-1]["cells"], title="loaded")
        assert ax2.get_title() == "loaded"
    plot._pyplot().close("all")


def test_save_animation_grabs_every_figure_at_the_first_ones_size(tmp_path):
    from PIL import Image

    def figures():
        for k, size in enumerate([(4.0, 3.0), (6.0, 2.0), (4.0, 3.0)]):
            fig = plot._pyplot().figure(figsize=size)
            fig.add_subplot().plot([0, 1], [0, k])
            yield fig

    assert plot.save_animation(figures(), tmp_path / "a" / "f.gif", dpi=50) == 3
    with Image.open(tmp_path / "a" / "f.gif") as im:
        assert im.n_frames == 3 and im.size == (200, 150)
    assert plot._pyplot().get_fignums() == []  # each frame closed once grabbed
    with pytest.raises(ValueError, match="no frames"):
        plot.save_animation(iter(()), tmp_path / "empty.gif")

