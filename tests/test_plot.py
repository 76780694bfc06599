"""Tests of the figure nodes (nodes/plot/): layouts checked on the Figure objects, files on disk, nodes in graphs."""
from __future__ import annotations

import os
import struct
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from flowgraph_nodes.plot import nodes as plot
from flowgraph_nodes.plot.output import new_figure, save_figure
from flowgraph_nodes.plot.strain import ALPHA_LABEL, BETA_LABEL, regular_grid, sample_layout, strain_figure
from flowgraph_nodes.plot.workspace import workspace_figure

ROOT = Path(__file__).resolve().parent.parent


def png_size(path) -> tuple[int, int]:
    data = Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def assert_svg(path) -> None:
    root = ET.parse(path).getroot()
    assert root.tag.rsplit("}", 1)[-1] == "svg"


def shuffled_grid(seed: int = 0):
    """A 5 x 4 (alpha x beta) grid in random order, and strains L1 = alpha, L2 = -beta, L3 = alpha + beta (1e-3)."""
    A, B = np.meshgrid([-20.0, -10.0, 0.0, 10.0, 20.0], [-15.0, -5.0, 5.0, 15.0])
    a, b = A.ravel(), B.ravel()
    order = np.random.default_rng(seed).permutation(a.size)
    a, b = a[order], b[order]
    s = np.column_stack([a, -b, a + b]) * 1e-3
    return a, b, s


def panels(fig):
    """The figure's data axes (not colour bars), in layout order."""
    return [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]


# --------------------------------------------------------------------------
# cheap import, no pyplot
# --------------------------------------------------------------------------

@pytest.mark.slow
def test_importing_the_module_loads_neither_matplotlib_nor_pyplot():
    code = textwrap.dedent("""
        import sys
        import flowgraph_nodes.plot.nodes as plot
        print('matplotlib' in sys.modules, 'matplotlib.pyplot' in sys.modules)
        fig = plot.strain_figure([0, 10, 0, 10], [0, 0, 5, 5], [[0.0], [0.1], [-0.1], [0.2]], ['L1'])
        fig.canvas.draw()
        print('matplotlib' in sys.modules, 'matplotlib.pyplot' in sys.modules)
        """)
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert out.split("\n")[:2] == ["False False", "True False"]


# --------------------------------------------------------------------------
# sample layouts
# --------------------------------------------------------------------------

@pytest.mark.parametrize("alpha, beta, expected", [
    ([0, 10, 0, 10], [0, 0, 5, 5], "grid"),
    ([10, 0, 0, 10, 5, 5], [5, 0, 5, 0, 0, 5], "grid"),                    # 3 x 2, shuffled
    (np.linspace(-30, 30, 7).repeat(3), np.tile(np.linspace(-0.3, 0.3, 3) * 100, 7), "grid"),  # float noise
    ([0, 10, 0, 10, 0], [0, 0, 5, 5, 0], "scatter"),                       # a duplicate
    ([0, 10, 0, 0], [0, 0, 5, 5], "scatter"),                              # a duplicate, a hole
    ([0, 10, 20, 0, 10], [0, 0, 0, 5, 5], "scatter"),                      # incomplete
    ([0, 10, 20], [3, 3, 3], "alpha"),
    ([-5, -5, -5, -5], [0, 10, 5, -5], "beta"),
    ([0, 10, 20], [0, 5, 0], "scatter"),                                   # a path
    ([5], [5], "scatter"),
    ([], [], "scatter"),
])
def test_sample_layout(alpha, beta, expected):
    assert sample_layout(alpha, beta) == expected


def test_regular_grid_indexes_the_samples_in_any_order():
    a, b, _ = shuffled_grid()
    alphas, betas, index = regular_grid(a, b)
    assert alphas.tolist() == [-20, -10, 0, 10, 20] and betas.tolist() == [-15, -5, 5, 15]
    assert index.shape == (4, 5)
    np.testing.assert_array_equal(a[index], np.broadcast_to(alphas, (4, 5)))
    np.testing.assert_array_equal(b[index], np.broadcast_to(betas[:, None], (4, 5)))


# --------------------------------------------------------------------------
# strain_figure
# --------------------------------------------------------------------------

def test_shuffled_grid_gives_one_colour_map_per_column_with_colour_bars():
    from matplotlib.collections import QuadMesh

    a, b, s = shuffled_grid()
    fig = strain_figure(a, b, s, ["L1", "L2", "L3"], title="strain")
    maps = panels(fig)
    assert len(maps) == 3 and len(fig.axes) == 6            # three maps, three colour bars
    assert [ax.get_title() for ax in maps] == ["L1", "L2", "L3"]
    alphas, betas, index = regular_grid(a, b)
    for k, ax in enumerate(maps):
        meshes = [c for c in ax.collections if isinstance(c, QuadMesh)]
        assert len(meshes) == 1
        # the grid is put back in order: values in percent at (beta row, alpha column)
        np.testing.assert_allclose(np.asarray(meshes[0].get_array()).reshape(4, 5), 100 * s[index, k])
        assert len(ax.collections) >= 2                       # the zero-strain contour
        assert ax.get_xlabel() == ALPHA_LABEL and ax.get_ylabel() == BETA_LABEL
    assert fig.get_suptitle() == "strain"


def test_grid_colour_scale_is_centred_on_zero_and_shared_on_request():
    a, b, s = shuffled_grid()
    s = s * [1.0, 3.0, 1.0]
    own = strain_figure(a, b, s, ["L1", "L2", "L3"])
    limits = [ax.collections[0].get_clim() for ax in panels(own)]
    assert limits[0] == pytest.approx((-2.0, 2.0)) and limits[1] == pytest.approx((-4.5, 4.5))
    shared = strain_figure(a, b, s, ["L1", "L2", "L3"], shared=True)
    assert len(shared.axes) == 4                                # one colour bar for all
    assert [ax.collections[0].get_clim() for ax in panels(shared)] == [pytest.approx((-4.5, 4.5))] * 3


def test_grid_of_one_signed_strain_has_no_zero_contour_and_a_sequential_map():
    a, b, s = shuffled_grid()
    fig = strain_figure(a, b, np.abs(s[:, :1]) + 0.001, ["cables"], units="")
    (ax,) = panels(fig)
    assert len(ax.collections) == 1
    assert ax.collections[0].get_cmap().name == "viridis"
    assert fig.axes[1].get_ylabel() == "strain"


def test_nan_strain_is_a_gap_in_the_map():
    a, b, s = shuffled_grid()
    s[3, 0] = np.nan
    fig = strain_figure(a, b, s[:, :1], ["L1"])
    alphas, betas, index = regular_grid(a, b)
    values = np.ma.asarray(panels(fig)[0].collections[0].get_array()).reshape(4, 5)
    assert values.mask.sum() == 1 and values.mask[index == 3].all()


def test_one_varying_angle_gives_a_line_per_column_against_it():
    alpha = np.array([20.0, -20.0, 0.0, 10.0, -10.0])
    s = np.column_stack([alpha, -alpha, alpha * 0]) * 1e-3
    s[2, 1] = np.nan
    fig = strain_figure(alpha, np.zeros(5), s, ["L1", "L2", "L3"])
    (ax,) = fig.axes
    lines = [ln for ln in ax.get_lines() if ln.get_label() in ("L1", "L2", "L3")]
    assert [ln.get_label() for ln in lines] == ["L1", "L2", "L3"]
    np.testing.assert_array_equal(lines[0].get_xdata(), [-20, -10, 0, 10, 20])   # sorted by angle
    np.testing.assert_allclose(lines[0].get_ydata(), [-2, -1, 0, 1, 2])
    assert np.isnan(lines[1].get_ydata()[2])                                     # a gap
    assert ax.get_xlabel() == ALPHA_LABEL and ax.get_ylabel() == "strain (%)"
    assert ax.get_legend() is not None

    fig = strain_figure(np.full(3, 5.0), [0, 10, 20], [[0.1], [0.2], [0.3]], ["L1"])
    assert fig.axes[0].get_xlabel() == BETA_LABEL


def test_a_path_gives_scatter_panels_with_hollow_markers_for_nan():
    from matplotlib.collections import PathCollection

    t = np.linspace(0, 2 * np.pi, 50)
    a, b = 30 * np.cos(t), 20 * np.sin(2 * t)
    s = np.column_stack([a, b]) * 1e-3
    s[7, 1] = np.nan
    fig = strain_figure(a, b, s, ["L1", "L2"], current=True)
    maps = panels(fig)
    assert len(maps) == 2 and len(fig.axes) == 4
    assert isinstance(maps[0].collections[0], PathCollection)
    assert len(maps[0].collections[0].get_offsets()) == 50
    assert len(maps[1].collections[0].get_offsets()) == 49 and len(maps[1].collections[1].get_offsets()) == 1
    assert len(maps[0].get_lines()) == 1                        # the current sample's ring


@pytest.mark.parametrize("count, geometry", [(1, (1, 1)), (2, (1, 2)), (3, (1, 3)), (4, (2, 2)), (5, (2, 3)),
                                             (7, (3, 3)), (9, (3, 3))])
def test_panel_layout_stays_readable(count, geometry):
    a, b, _ = shuffled_grid()
    s = np.outer(a, np.arange(1, count + 1)) * 1e-4
    fig = strain_figure(a, b, s, [f"c{k}" for k in range(count)])
    maps = panels(fig)
    assert len(maps) == count
    assert {ax.get_subplotspec().get_geometry()[:2] for ax in maps} == {geometry}
    width, height = fig.get_size_inches()
    assert width / geometry[1] >= 3.5 and height / geometry[0] >= 3.0


@pytest.mark.parametrize("args, port", [
    (([0, 1], [0, 1, 2], [[0], [0]], ["L1"]), "'beta'"),
    (([0, 1], [0, 1], [[0, 0], [0, 0], [0, 0]], ["L1", "L2"]), "'strains'"),
    (([0, 1], [0, 1], [[0, 0], [0, 0]], ["L1"]), "'labels'"),
    (([0, 1], [0, 1], [["a", 0], [0, 0]], ["L1", "L2"]), "'strains'"),
    (([0, np.nan], [0, 1], [[0], [0]], ["L1"]), "'alpha'"),
    (([[0, 1], [2, 3]], [0, 1, 2, 3], [[0]] * 4, ["L1"]), "'alpha'"),
])
def test_strain_figure_errors_name_the_argument(args, port):
    with pytest.raises(ValueError, match=port):
        strain_figure(*args)


def test_strain_figure_accepts_one_column_as_a_vector_and_default_labels():
    fig = strain_figure([0, 1, 2], [0, 0, 0], [0.0, 0.1, 0.2], None)
    assert [ln.get_label() for ln in fig.axes[0].get_lines()][:1] == ["strain 1"]
    with pytest.raises(ValueError, match="units"):
        strain_figure([0, 1], [0, 0], [0, 1], ["L1"], units="permille")


# --------------------------------------------------------------------------
# workspace_figure
# --------------------------------------------------------------------------

def cap(name, length, half_angle, n=60, seed=0, **extra):
    """Tips on a spherical cap of radius ``length`` (m) up to ``half_angle`` (deg) from z."""
    rng = np.random.default_rng(seed)
    u, v = np.radians(rng.uniform(0, half_angle, n)), rng.uniform(0, 2 * np.pi, n)
    tips = np.column_stack([length * np.sin(u) * np.cos(v), length * np.sin(u) * np.sin(v), length * np.cos(u)])
    return {"name": name, "tips": tips, "tilts": np.degrees(u), **extra}


PAPER = [cap("high stiffness", 0.22, 18, reach=0.22, radius=0.07, angle=38),
         cap("low stiffness", 0.31, 34, seed=1, reach=0.31, radius=0.175, angle=74)]


def test_workspace_figure_compares_the_states_side_by_side_on_the_same_limits():
    fig = workspace_figure(PAPER, title="range of motion")
    assert len(fig.axes) == 6
    geometry = {ax.get_subplotspec().get_geometry()[:2] for ax in fig.axes}
    assert geometry == {(3, 2)}
    side = [ax for ax in fig.axes if ax.get_ylabel() == "z (mm)"]
    top = [ax for ax in fig.axes if ax.get_ylabel() == "y (mm)"]
    hist = [ax for ax in fig.axes if ax.get_ylabel() == "samples"]
    assert len(side) == len(top) == len(hist) == 2
    for row in (side, top, hist):
        assert row[0].get_xlim() == row[1].get_xlim() and row[0].get_ylim() == row[1].get_ylim()
    assert side[0].get_xlim() == top[0].get_xlim()
    # the largest state fits: 310 mm reach up the axis, a 175 mm circle
    assert side[0].get_ylim()[1] > 310 and top[0].get_xlim()[1] > 175 and top[0].get_xlim()[0] < -175

    assert side[0].get_title() == "high stiffness\nD = 220 mm, R = 70 mm, θ = 38°"
    assert side[1].get_title() == "low stiffness\nD = 310 mm, R = 175 mm, θ = 74°"
    side_legend = [t.get_text() for t in side[1].get_legend().get_texts()]
    assert "reach D = 310 mm" in side_legend and "max angle θ = 74°" in side_legend
    assert "working radius R = 175 mm" in [t.get_text() for t in top[1].get_legend().get_texts()]
    assert fig.get_suptitle() == "range of motion"


def test_workspace_geometry_is_drawn_in_mm():
    fig = workspace_figure(PAPER)
    top = [ax for ax in fig.axes if ax.get_ylabel() == "y (mm)"][0]
    circle = next(ln for ln in top.get_lines() if ln.get_label().startswith("working radius"))
    np.testing.assert_allclose(np.hypot(circle.get_xdata(), circle.get_ydata()), 70.0)
    side = [ax for ax in fig.axes if ax.get_ylabel() == "z (mm)"][0]
    ray = next(ln for ln in side.get_lines() if ln.get_label().startswith("max angle"))
    x, z = ray.get_xdata(), ray.get_ydata()
    assert np.degrees(np.arctan2(abs(x[1] - x[0]), z[1] - z[0])) == pytest.approx(38.0)
    assert np.hypot(x[1] - x[0], z[1] - z[0]) == pytest.approx(220.0)
    tips = side.collections[0].get_offsets()
    np.testing.assert_allclose(tips[:, 1], PAPER[0]["tips"][:, 2] * 1000)


def test_workspace_accepts_objects_and_fills_in_missing_numbers():
    tips = np.array([[0.0, 0.0, 0.3], [0.1, 0.0, 0.2], [0.0, -0.05, 0.25]])
    state = SimpleNamespace(name="soft", tips=tips, base=(0.0, 0.0, 0.05))
    fig = workspace_figure([state])
    assert len(fig.axes) == 2                                      # no tilts: no histogram
    reach = np.linalg.norm(tips - [0, 0, 0.05], axis=1).max()
    angle = np.degrees(np.arctan2(0.1, 0.15))
    assert fig.axes[0].get_title() == f"soft\nD = {reach * 1000:.0f} mm, R = 100 mm, θ = {angle:.0f}°"


@pytest.mark.parametrize("states, message", [
    ([], "'workspaces': no stiffness states"),
    ([{"name": "high"}], r"'workspaces' item 0 \(high\): missing 'tips'"),
    ([{"tips": [[0, 0, 1]]}, {"name": "low", "tips": [[0, 0]]}], r"'workspaces' item 1 \(low\): 'tips' must have shape \(K, 3\)"),
    ([{"tips": [[0, 0, 1]], "base": [0, 0]}], "'base' must be 3 coordinates"),
    ([{"tips": [[0, 0, 1]], "reach": "far"}], "'reach' must be a number"),
])
def test_workspace_errors_name_the_state(states, message):
    with pytest.raises(ValueError, match=message):
        workspace_figure(states)


# --------------------------------------------------------------------------
# save_figure: formats, names, atomic writes
# --------------------------------------------------------------------------

@pytest.fixture
def small_figure():
    return strain_figure([0, 10, 20], [0, 0, 0], [[0.0], [0.01], [0.02]], ["L1"])


@pytest.mark.parametrize("name", ["strain", "strain.png", "strain.SVG"])
def test_save_figure_writes_every_format_beside_the_stem(tmp_path, small_figure, name):
    written = save_figure(small_figure, tmp_path / "out" / "deep" / name, ("png", "svg"))
    assert written == [str(tmp_path / "out" / "deep" / "strain.png"), str(tmp_path / "out" / "deep" / "strain.svg")]
    width, height = png_size(written[0])
    assert 400 <= width <= 4000 and 300 <= height <= 4000
    assert_svg(written[1])
    assert sorted(os.listdir(tmp_path / "out" / "deep")) == ["strain.png", "strain.svg"]


def test_save_figure_relative_path_and_a_dotted_name(tmp_path, small_figure, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert save_figure(small_figure, "run.1") == [str(tmp_path / "run.1.png")]
    png_size(tmp_path / "run.1.png")


def test_save_figure_refuses_an_unknown_format(tmp_path, small_figure):
    with pytest.raises(ValueError, match="unknown image format 'bmpx'.*png"):
        save_figure(small_figure, tmp_path / "a", ["png", "bmpx"])
    assert list(tmp_path.iterdir()) == []


def test_a_failed_render_leaves_the_previous_file_and_no_temporary_file(tmp_path, small_figure, monkeypatch):
    from matplotlib.figure import Figure

    (path,) = save_figure(small_figure, tmp_path / "s.png")
    before = Path(path).read_bytes()

    def broken(self, fh, **kw):
        fh.write(b"\x89PNG half an image")
        raise RuntimeError("renderer crashed")

    monkeypatch.setattr(Figure, "savefig", broken)
    with pytest.raises(RuntimeError, match="renderer crashed"):
        save_figure(strain_figure([0, 1], [0, 0], [[5.0], [6.0]], ["other"]), tmp_path / "s.png")
    assert Path(path).read_bytes() == before
    assert os.listdir(tmp_path) == ["s.png"]


# --------------------------------------------------------------------------
# plot.strain in graphs
# --------------------------------------------------------------------------

def _recorder(monkeypatch, draw: bool) -> list:
    calls = []
    original = plot.strain_figure

    def record(alpha, beta, strains, labels, **kw):
        calls.append((np.array(alpha), np.array(beta), np.array(strains), list(labels)))
        # a blank figure renders in milliseconds: the tests that count writes need no real plot
        return original(alpha, beta, strains, labels, **kw) if draw else new_figure(2.0, 1.5)

    monkeypatch.setattr(plot, "strain_figure", record)
    return calls


@pytest.fixture
def recorded(monkeypatch):
    """Every strain_figure call the nodes make: (alpha, beta, strains, labels)."""
    return _recorder(monkeypatch, draw=True)


@pytest.fixture
def counted(monkeypatch):
    """Like ``recorded``, but the files written are blank figures (fast)."""
    return _recorder(monkeypatch, draw=False)


def sweep_graph(path, *, extra: str = "", strains=None, labels="[L1, L2, L3, saddle]") -> str:
    a, b, s = shuffled_grid()
    s = np.column_stack([s, s[:, 0] * 0.01]) if strains is None else strains
    return f"""
        nodes:
          sweep: {{type: core.value, params: {{value: {{alpha: {a.tolist()}, beta: {b.tolist()}}}}}}}
          a: {{type: core.expression, params: {{expr: "d"}}, in: {{d: sweep.value}}}}
          s: {{type: core.value, params: {{value: {np.asarray(s).tolist()}}}}}
          p:
            type: plot.strain
            params: {{path: {str(path)!r}, labels: {labels}{extra},
                      alpha: {a.tolist()}, beta: {b.tolist()}}}
            in: {{strains: s.value}}
        """


@pytest.mark.slow
def test_strain_node_writes_png_and_svg_of_the_whole_sweep(load, tmp_path, recorded):
    g = load(sweep_graph(tmp_path / "figs" / "strain"))
    g.solve()
    assert g.status("p").state == "ok", g.status("p").message
    files = g.get("p.files")
    assert files == [str(tmp_path / "figs" / "strain.png"), str(tmp_path / "figs" / "strain.svg")]
    assert g.get("p.samples") == 20
    png_size(files[0])
    assert_svg(files[1])
    assert len(recorded) == 1 and recorded[0][3] == ["L1", "L2", "L3", "saddle"]


def test_strain_node_rewrites_when_the_inputs_change(load, tmp_path, counted):
    g = load(sweep_graph(tmp_path / "strain.png", extra=", formats: [png]"))
    g.solve()
    assert g.get("p.files") == [str(tmp_path / "strain.png")]
    first = os.stat(tmp_path / "strain.png").st_ino
    g.solve()
    assert len(counted) == 1                                   # nothing changed: no rewrite
    _, _, s = shuffled_grid()
    g.set("s.value", (np.column_stack([s, s[:, 0]]) * -3).tolist())
    g.solve()
    assert len(counted) == 2
    assert os.stat(tmp_path / "strain.png").st_ino != first     # a new file renamed over the old one


def test_strain_node_select_takes_labels_and_patterns(load, tmp_path, counted):
    g = load(sweep_graph(tmp_path / "s", extra=", select: ['L*'], formats: [png]"))
    g.solve()
    assert counted[-1][3] == ["L1", "L2", "L3"]
    np.testing.assert_array_equal(counted[-1][2], shuffled_grid()[2])
    g.set("p.select", ["saddle", "L2"])
    g.solve()
    assert counted[-1][3] == ["saddle", "L2"]


def test_strain_node_select_matching_nothing_lists_the_labels(load, tmp_path):
    g = load(sweep_graph(tmp_path / "s", extra=", select: ['tendon*']"))
    g.solve()
    st = g.status("p")
    assert st.state == "error"
    assert st.message == ("ValueError: input 'select': ['tendon*'] matches none of the labels; "
                          "available: L1, L2, L3, saddle")
    assert not (tmp_path / "s.png").exists()


@pytest.mark.parametrize("strains, labels, message", [
    (np.zeros((19, 4)), "[L1, L2, L3, saddle]", "input 'strains': shape (19, 4) has 19 rows, but 'alpha' and 'beta' have 20"),
    (np.zeros((20, 4)), "[L1, L2, L3]", "input 'labels': 3 labels for 4 strain columns"),
    (np.zeros((20, 4, 2)), "[L1, L2, L3, saddle]", "input 'strains': expected shape (K, C) = (20, C), got (20, 4, 2)"),
])
def test_strain_node_validation_errors_name_the_port(load, tmp_path, strains, labels, message):
    g = load(sweep_graph(tmp_path / "s", strains=strains, labels=labels))
    g.solve()
    st = g.status("p")
    assert st.state == "error" and message in st.message


@pytest.mark.slow
def test_strain_node_nan_strains_are_allowed(load, tmp_path):
    a, b, s = shuffled_grid()
    s[[0, 5], 1] = np.nan
    g = load(sweep_graph(tmp_path / "s", strains=s, labels="[L1, L2, L3]"))
    g.solve()
    assert g.status("p").state == "ok"
    png_size(tmp_path / "s.png")


@pytest.mark.slow
def test_strain_node_relative_path_is_relative_to_the_graph_file(load, tmp_path, monkeypatch):
    folder = tmp_path / "project"
    folder.mkdir()
    graph_file = folder / "g.yaml"
    graph_file.write_text("flowgraph: 1\n" + textwrap.dedent(sweep_graph("out/strain")).strip() + "\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    g = load(str(graph_file))
    g.solve()
    assert g.get("p.files") == [str(folder / "out" / "strain.png"), str(folder / "out" / "strain.svg")]
    assert sorted(os.listdir(folder / "out")) == ["strain.png", "strain.svg"]
    assert list(elsewhere.iterdir()) == []


@pytest.mark.slow
def test_strain_node_failed_render_keeps_the_previous_image(load, tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    g = load(sweep_graph(tmp_path / "s", extra=", formats: [png]"))
    g.solve()
    before = (tmp_path / "s.png").read_bytes()

    def broken(self, fh, **kw):
        fh.write(b"partial")
        raise MemoryError("out of memory while rendering")

    monkeypatch.setattr(Figure, "savefig", broken)
    g.set("s.value", np.ones((20, 4)).tolist())
    g.solve()
    assert g.status("p").state == "error"
    assert "out of memory" in g.status("p").message
    assert (tmp_path / "s.png").read_bytes() == before
    assert os.listdir(tmp_path) == ["s.png"]


def test_strain_node_bad_params_are_node_errors(load, tmp_path):
    g = load(sweep_graph(tmp_path / "s", extra=", formats: [png, gif89]"))
    g.solve()
    assert g.status("p").state == "error"
    assert "unknown image format 'gif89'" in g.status("p").message


# --------------------------------------------------------------------------
# plot.strain, live mode
# --------------------------------------------------------------------------

def live_graph(path, *, extra: str = "") -> str:
    return f"""
        nodes:
          t: {{type: core.timer}}
          a: {{type: core.expression, params: {{expr: "5 * n"}}, in: {{n: t.ticks}}}}
          b: {{type: core.expression, params: {{expr: "n % 3"}}, in: {{n: t.ticks}}}}
          s: {{type: core.expression, params: {{expr: "[n * 0.001, -n * 0.001, 0.0]"}}, in: {{n: t.ticks}}}}
          p:
            type: plot.strain
            params: {{path: {str(path)!r}, live: true, labels: [L1, L2, L3], formats: [png]{extra}}}
            in: {{alpha: a.result, beta: b.result, strains: s.result}}
        """


@pytest.mark.slow
def test_live_mode_appends_one_sample_per_compute_and_rewrites(load, tmp_path, recorded):
    g = load(live_graph(tmp_path / "live"))
    inodes = []
    for n in range(1, 4):
        g.run(ticks=1, dt=0.1)
        assert g.get("p.samples") == n
        png_size(tmp_path / "live.png")
        inodes.append(os.stat(tmp_path / "live.png").st_ino)
    assert g.status("p").state == "ok", g.status("p").message
    assert len(recorded) == 3                                   # min_interval 0: rewritten every tick
    assert inodes[0] != inodes[1] != inodes[2]                  # each a new file renamed over the old
    alpha, beta, strains, labels = recorded[-1]
    np.testing.assert_array_equal(alpha, [5, 10, 15])
    np.testing.assert_array_equal(beta, [1, 2, 0])
    np.testing.assert_allclose(strains[:, 0], [0.001, 0.002, 0.003])
    assert labels == ["L1", "L2", "L3"]
    assert g.get("p.files") == [str(tmp_path / "live.png")]
    g.close()
    assert len(recorded) == 3                                   # nothing pending at close


def test_live_mode_keeps_a_rolling_history(load, tmp_path, counted):
    g = load(live_graph(tmp_path / "live", extra=", history: 3"))
    g.run(ticks=6, dt=0.1)
    assert g.get("p.samples") == 3
    np.testing.assert_array_equal(counted[-1][0], [20, 25, 30])


def test_live_mode_respects_min_interval_and_writes_at_close(load, tmp_path, counted, monkeypatch):
    clock = [100.0]
    monkeypatch.setattr(plot, "_clock", lambda: clock[0])
    g = load(live_graph(tmp_path / "live", extra=", min_interval: 1.0"))
    g.run(ticks=1, dt=0.1)
    assert len(counted) == 1                                   # the first sample is always written
    for _ in range(3):
        clock[0] += 0.3
        g.run(ticks=1, dt=0.3)
    assert len(counted) == 1 and g.get("p.samples") == 4
    clock[0] += 0.2                                             # 1.1 s since the write
    g.run(ticks=1, dt=0.2)
    assert len(counted) == 2 and len(counted[-1][0]) == 5
    clock[0] += 0.1
    g.run(ticks=1, dt=0.1)
    assert len(counted) == 2
    g.close()                                                   # the pending sample is written
    assert len(counted) == 3 and len(counted[-1][0]) == 6


def test_live_mode_pending_rewrite_is_done_by_a_later_tick(load, tmp_path, counted, monkeypatch):
    clock = [0.0]
    monkeypatch.setattr(plot, "_clock", lambda: clock[0])
    g = load("""
        nodes:
          a: {type: core.value, params: {value: 1.0}}
          p: {type: plot.strain, params: {path: PATH, live: true, min_interval: 5.0, beta: 0.0,
                                          strains: [0.1, 0.2], labels: [L1, L2], formats: [png]},
              in: {alpha: a.value}}
        """.replace("PATH", repr(str(tmp_path / "x"))))
    g.run(ticks=1, dt=1.0)
    g.set("a.value", 2.0)
    clock[0] = 1.0
    g.run(ticks=1, dt=1.0)
    assert len(counted) == 1 and g.get("p.samples") == 2
    clock[0] = 6.0
    g.run(ticks=1, dt=1.0)                                      # no new sample, but the interval passed
    assert len(counted) == 2 and len(counted[-1][0]) == 2
    g.run(ticks=1, dt=1.0)
    assert len(counted) == 2 and g.get("p.samples") == 2       # unchanged input: no sample, no write


def test_live_mode_restarts_the_history_when_the_columns_change(load, tmp_path, counted):
    g = load(live_graph(tmp_path / "live"))
    g.run(ticks=2, dt=0.1)
    g.set("p.labels", ["A", "B", "C"])
    g.run(ticks=1, dt=0.1)
    assert g.get("p.samples") == 1 and counted[-1][3] == ["A", "B", "C"]
    assert g.status("p").warnings == ["columns changed from ['L1', 'L2', 'L3'] to ['A', 'B', 'C']: history restarted"]


def test_live_mode_rejects_a_whole_sweep(load, tmp_path):
    g = load(f"""
        nodes:
          p: {{type: plot.strain, params: {{path: {str(tmp_path / 'x')!r}, live: true, alpha: [0, 1], beta: [0, 1],
                                            strains: [[0.1], [0.2]], labels: [L1]}}}}
        """)
    g.solve()
    assert g.status("p").state == "error"
    assert "input 'alpha': live mode takes one configuration per compute (a number), got 2 values" in g.status("p").message


def test_live_mode_select_matching_nothing_is_an_error(load, tmp_path):
    g = load(live_graph(tmp_path / "live", extra=", select: [saddle]"))
    g.run(ticks=1, dt=0.1)
    assert g.status("p").state == "error"
    assert "input 'select'" in g.status("p").message and "available: L1, L2, L3" in g.status("p").message


# --------------------------------------------------------------------------
# plot.workspace in graphs
# --------------------------------------------------------------------------

@pytest.mark.slow
def test_workspace_node_writes_both_states(load, tmp_path):
    text = f"""
        nodes:
          w:
            type: core.value
            params:
              value:
                - {{name: high stiffness, tips: [[0, 0, 0.22], [0.05, 0, 0.21], [0, 0.07, 0.2]], tilts: [0, 14, 20],
                    reach: 0.22, radius: 0.07, angle: 38}}
                - {{name: low stiffness, tips: [[0, 0, 0.31], [0.17, 0, 0.25], [0, -0.1, 0.29]], tilts: [0, 50, 74],
                    reach: 0.31, radius: 0.175, angle: 74}}
          p: {{type: plot.workspace, params: {{path: {str(tmp_path / 'rom.png')!r}, title: Range of motion}},
              in: {{workspaces: w.value}}}}
        """
    g = load(text)
    g.solve()
    assert g.status("p").state == "ok", g.status("p").message
    assert g.get("p.files") == [str(tmp_path / "rom.png"), str(tmp_path / "rom.svg")]
    width, height = png_size(tmp_path / "rom.png")
    assert width > height / 2 and 600 <= width <= 4000
    assert_svg(tmp_path / "rom.svg")

    # objects with the same attributes work too; a bad one is an error naming the port and the state
    g.set("w.value", [SimpleNamespace(name="soft", tips=np.array([[0.0, 0.0, 0.3], [0.1, 0.0, 0.28]]))])
    g.solve()
    assert g.status("p").state == "ok"
    g.set("w.value", [{"name": "broken", "tips": [[0, 0]]}])
    g.solve()
    st = g.status("p")
    assert st.state == "error"
    assert "input 'workspaces' item 0 (broken): 'tips' must have shape (K, 3), got (1, 2)" in st.message
    png_size(tmp_path / "rom.png")                               # the previous image is still there


@pytest.mark.slow
def test_live_mode_in_the_background_never_holds_up_a_tick(load, tmp_path, monkeypatch):
    """A slow figure (0.3 s) drawn in the worker: each tick returns at once, the newest history is drawn,
    and at close the last figure, with every sample, is on disk."""
    import time as _time

    import flowgraph_nodes.plot.nodes as plot

    drawn = []
    real = plot.strain_figure

    def slow(a, b, s, names, **kw):
        _time.sleep(0.3)
        drawn.append(len(a))
        return real(a, b, s, names, **kw)

    monkeypatch.setattr(plot, "strain_figure", slow)
    g = load(live_graph(tmp_path / "bg", extra=", background: true, worker: thread"))
    t0 = _time.perf_counter()
    g.run(ticks=6, dt=0.1)
    assert _time.perf_counter() - t0 < 0.3                    # no tick waited for a render
    g.close()
    assert drawn and drawn[-1] == 6 and len(drawn) < 6          # renders coalesced; the last has all samples
    assert png_size(tmp_path / "bg.png")


def test_live_mode_background_failure_is_reported_on_the_node(load, tmp_path, monkeypatch):
    import flowgraph_nodes.plot.nodes as plot

    def broken(*args, **kw):
        raise OSError("disk full")

    monkeypatch.setattr(plot, "save_figure", broken)
    g = load(live_graph(tmp_path / "bg", extra=", background: true, worker: thread"))
    g.run(ticks=1, dt=0.1)
    import time as _time

    for _ in range(100):                                          # let the worker fail
        _time.sleep(0.05)
        g.run(ticks=1, dt=0.1)
        if g.status("p").state == "error":
            break
    assert g.status("p").state == "error" and "disk full" in g.status("p").message


def test_live_mode_background_warnings_land_on_the_plot_node_only(load, tmp_path, monkeypatch):
    """flowgraph.warn in the worker thread (no running node there) is reported by plot.strain itself,
    at its next compute and at close, never on the nodes that happen to run meanwhile."""
    import time as _time

    import flowgraph
    import flowgraph_nodes.plot.nodes as plot

    def warning_figure(a, b, s, names, **kw):
        flowgraph.warn(f"drawn in the worker from {len(a)} samples")
        return new_figure(2.0, 1.5)

    monkeypatch.setattr(plot, "strain_figure", warning_figure)
    g = load(live_graph(tmp_path / "bg", extra=", background: true, worker: thread"))
    seen = []
    for _ in range(100):
        g.run(ticks=1, dt=0.1)
        assert all(not g.status(n).warnings for n in ("t", "a", "b", "s")), g.problems
        assert g.status("p").state == "ok", g.status("p").message
        seen += g.status("p").warnings
        if seen:
            break
        _time.sleep(0.05)
    assert seen and all(w.startswith("drawn in the worker from ") for w in seen)
    g.close()
    assert g.status("p").warnings[-1] == f"drawn in the worker from {g.get('p.samples')} samples"
    assert all(not g.status(n).warnings for n in ("t", "a", "b", "s"))


@pytest.mark.slow
def test_live_mode_background_process_draws_the_last_history_and_reports_its_files(load, tmp_path):
    """The default background worker is a process: the tick only hands over the history; at close
    the figure of every sample is on disk and the node's files output names it."""
    from flowgraph_nodes.plot.background import ProcessWriter

    g = load(live_graph(tmp_path / "proc", extra=", background: true"))
    g.run(ticks=5, dt=0.1)
    node = g.scheduler.instances[g.scheduler.position["p"]]
    assert isinstance(node._writer, ProcessWriter)
    g.close()
    assert g.status("p").state == "ok", g.status("p").message
    assert png_size(tmp_path / "proc.png")
    assert node.writes >= 1 and node._files == [str(tmp_path / "proc.png")]


def test_process_writer_reports_a_failure_and_stops_cleanly():
    from flowgraph_nodes.plot.background import ProcessWriter

    writer = ProcessWriter(int, "test")           # int("not a number") raises in the worker
    writer.submit("12")
    writer.submit("not a number")                 # replaces nothing in flight, waits for it
    writer.close()
    failure, warnings = writer.report()
    assert writer.results == [12] and isinstance(failure, RuntimeError) and "ValueError" in str(failure)
