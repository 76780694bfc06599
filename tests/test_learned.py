"""Model-free IK by polynomial regression (nodes/_learned.py) and the node kinematics.learned."""
from __future__ import annotations

import math
import shutil
import textwrap
from pathlib import Path

import numpy as np
import pytest

from flowgraph_nodes.robot.learned import (DATA_FILE, PolynomialModel, linear_map, load_training, monomial_exponents, monomials,
                            rmse, select_degree, split)

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "model-free-robotics" / "training.csv"


@pytest.fixture(scope="module")
def data():
    return load_training()


# ------------------------------------------------------------------------------------------ data
def test_shipped_file_loads(data):
    assert len(data) == 1000 and data.L.shape == (1000, 3)
    assert data.columns == ("α", "β", "L1", "L2", "L3")          # the BOM is not part of the first name
    np.testing.assert_allclose(data.L.sum(axis=1), 0.0, atol=1.1e-6)
    assert np.all(np.abs(data.alpha) <= 180) and np.all(np.abs(data.beta) <= 180)
    assert DATA_FILE.read_bytes().startswith(b"\xef\xbb\xbf")


@pytest.mark.skipif(not SHARED.exists(), reason="../shared is not here")
def test_shipped_file_is_the_shared_copy_byte_for_byte():
    assert DATA_FILE.read_bytes() == SHARED.read_bytes()


def write(tmp_path, text, name="d.csv"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text).lstrip("\n"), encoding="utf-8")
    return p


def test_any_five_column_csv_with_a_header_loads(tmp_path):
    p = write(tmp_path, """
        alpha,beta,L1,L2,L3
        1,2,3,4,5

        -1.5, 2e1 ,0,0,0
        """)
    d = load_training(p)
    assert d.columns == ("alpha", "beta", "L1", "L2", "L3") and len(d) == 2
    assert d.alpha.tolist() == [1.0, -1.5] and d.beta.tolist() == [2.0, 20.0]
    assert d.L.tolist() == [[3.0, 4.0, 5.0], [0.0, 0.0, 0.0]]


@pytest.mark.parametrize("text, message", [
    ("a,b,c,d,e\n1,2,3,4,5\n1,2,3,4\n", "{p}:3: expected 5 numbers, got 4"),
    ("a,b,c,d,e\n1,2,3,4,5\n\n1,2,x,4,5\n", "{p}:4: column 3 (c): 'x' is not a number"),
    ("a,b,c,d,e\n1,2,3,4,nan\n", "{p}:2: column 5 (e): 'nan' is not finite"),
    ("1,2,3,4,5\n", "{p}:1: expected a header row"),
    ("a,b,c\n1,2,3\n", "{p}:1: expected a header of 5 columns"),
    ("", "{p}: empty"),
    ("a,b,c,d,e\n", "{p}: a header but no data rows"),
])
def test_bad_csv_errors_name_file_and_line(tmp_path, text, message):
    p = tmp_path / "bad.csv"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(ValueError) as info:
        load_training(p)
    assert str(info.value).startswith(message.format(p=p))


def test_missing_file_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="training data not found: .*nowhere.csv"):
        load_training(tmp_path / "nowhere.csv")
    with pytest.raises(ValueError, match="is a folder"):
        load_training(tmp_path)


# --------------------------------------------------------------------------------------- features
def test_monomials_are_every_term_up_to_the_degree():
    e = monomial_exponents(3)
    assert len(e) == 10 and set(map(tuple, e.tolist())) == {(i, j) for i in range(4) for j in range(4) if i + j <= 3}
    x, y = np.array([2.0, -1.0]), np.array([3.0, 0.5])
    F = monomials(x, y, 3)
    np.testing.assert_allclose(F, np.stack([x ** i * y ** j for i, j in e], axis=-1))


def test_split_is_seeded_and_complete():
    a, b = split(1000, 0.2, seed=0), split(1000, 0.2, seed=0)
    assert np.array_equal(a[0], b[0]) and len(a[1]) == 200
    assert not np.array_equal(split(1000, 0.2, seed=1)[1], a[1])
    assert sorted(np.concatenate(a).tolist()) == list(range(1000))


def test_rmse_by_hand():
    per, total = rmse([[1.0, 0.0], [1.0, 2.0]], [[0.0, 0.0], [0.0, 0.0]])
    assert per.tolist() == [1.0, math.sqrt(2.0)] and total == pytest.approx(math.sqrt(6 / 4))


# ---------------------------------------------------------------------------------------- fitting
def known_polynomial(a, b):
    """A degree-3 map from degrees to three outputs, with every kind of term."""
    return np.stack([0.5 + 0.02 * a - 0.3e-3 * a * b + 2e-6 * a ** 3,
                     -1.0 + 0.01 * b + 4e-4 * b * b - 1e-6 * a * a * b,
                     3.0 - 0.05 * a + 0.07 * b + 1e-6 * a * b * b], axis=-1)


@pytest.mark.parametrize("degree", [3, 4, 6])
def test_recovers_a_known_polynomial_exactly(degree):
    rng = np.random.default_rng(2)
    a, b = rng.uniform(-150, 170, 300), rng.uniform(-180, 120, 300)
    model = PolynomialModel(degree).fit(a, b, known_polynomial(a, b))
    a2, b2 = rng.uniform(-150, 170, (7, 11)), rng.uniform(-180, 120, (7, 11))
    got = model.predict(a2, b2)
    assert got.shape == (7, 11, 3)
    np.testing.assert_allclose(got, known_polynomial(a2, b2), rtol=0, atol=1e-9)


def test_a_lower_degree_cannot_recover_it():
    rng = np.random.default_rng(2)
    a, b = rng.uniform(-150, 170, 300), rng.uniform(-180, 120, 300)
    model = PolynomialModel(2).fit(a, b, known_polynomial(a, b))
    assert rmse(model.predict(a, b), known_polynomial(a, b))[1] > 0.1


def test_ridge_shrinks_and_zero_ridge_is_least_squares():
    rng = np.random.default_rng(4)
    a, b = rng.uniform(-90, 90, 100), rng.uniform(-90, 90, 100)
    y = known_polynomial(a, b) + rng.normal(0, 0.1, (100, 3))
    plain, zero = PolynomialModel(3).fit(a, b, y), PolynomialModel(3, ridge=0.0).fit(a, b, y)
    np.testing.assert_array_equal(plain.coef, zero.coef)
    heavy = PolynomialModel(3, ridge=1e3).fit(a, b, y)
    assert np.abs(heavy.coef[1:]).sum() < 0.1 * np.abs(plain.coef[1:]).sum()


def test_predict_is_vectorised_like_a_loop():
    rng = np.random.default_rng(6)
    a, b = rng.uniform(-90, 90, 50), rng.uniform(-90, 90, 50)
    model = PolynomialModel(3).fit(a, b, known_polynomial(a, b))
    batch = model.predict(a[:5], b[:5])
    for i in range(5):
        np.testing.assert_allclose(batch[i], model.predict(a[i], b[i]), rtol=0, atol=1e-12)


@pytest.mark.parametrize("kwargs", [{"degree": 0}, {"degree": 2.5}, {"ridge": -1.0}])
def test_bad_model_settings(kwargs):
    with pytest.raises(ValueError):
        PolynomialModel(**kwargs)


def test_too_few_samples_for_the_degree():
    with pytest.raises(ValueError, match="10 terms"):
        PolynomialModel(3).fit(np.zeros(5), np.zeros(5), np.zeros((5, 3)))


# ------------------------------------------------------------------------------ on the shipped data
def test_degree_3_beats_the_linear_map_on_held_out_rows(data):
    """Measured: degree 3 held-out RMSE 29.18 (data units, 200 of 1000 rows, seed 0), the linear
    map 43.70, a fitted degree-1 model 30.59, predicting zero 34.37.  The assertions compare."""
    e = PolynomialModel.train(data, 3, test_fraction=0.2, seed=0).evaluation
    assert e.n_train == 800 and e.n_test == 200
    assert e.rmse_test_all < e.rmse_linear_map_all
    assert e.rmse_test_all < e.rmse_degree1_all
    assert e.rmse_test_all < e.rmse_zero_all < e.rmse_linear_map_all     # the linear map is worse than nothing
    assert np.all(e.rmse_test < e.rmse_linear_map)                      # for each tendon too


def test_baselines_are_computed_on_the_held_out_rows(data):
    e = PolynomialModel.train(data, 3, seed=0).evaluation
    _, test = split(len(data), 0.2, seed=0)
    te = data.subset(test)
    assert e.rmse_linear_map_all == pytest.approx(rmse(linear_map(te.alpha, te.beta), te.L)[1], rel=1e-15)
    assert e.rmse_zero_all == pytest.approx(float(np.sqrt(np.mean(te.L ** 2))), rel=1e-15)


def test_report_is_readable(data):
    model = PolynomialModel.train(data, 3)
    e, lines = model.evaluation, model.report.splitlines()
    assert lines[0].startswith("polynomial model of degree 3 (10 terms")
    assert "800 fitted, 200 held out" in lines[1]
    assert lines[2].split() == ["RMSE", "(data", "units)", "L1", "L2", "L3", "all"]
    assert [ln.split()[0] for ln in lines[3:]] == ["degree", "degree", "fitted", "linear", "predict"]
    held_out = [float(v) for v in lines[4].split()[-4:]]            # L1, L2, L3, all, to 3 decimals
    np.testing.assert_allclose(held_out, [*e.rmse_test, e.rmse_test_all], atol=5e-4)


def test_no_held_out_rows(data):
    e = PolynomialModel.train(data, 3, test_fraction=0.0).evaluation
    assert e.n_test == 0 and math.isnan(e.rmse_test_all) and math.isfinite(e.rmse_train_all)


def test_select_degree_prefers_three_here(data):
    scan = select_degree(data, degrees=(1, 2, 3, 4), folds=5, seed=0)
    assert scan.rmse[2] < scan.rmse[0] and scan.rmse[2] < scan.rmse[1]
    assert scan.chosen == 3 and "degree 3" in scan.report


# ------------------------------------------------------------------------------------- the node
def test_node_on_the_shipped_data(load, data):
    g = load("""
        nodes:
          one: {type: kinematics.learned, params: {alpha: 20, beta: -10}}
          many: {type: kinematics.learned, params: {alpha: [20, 0, -45], beta: [-10, 30, 5]}}
        """)
    g.solve()
    model = PolynomialModel.train(data, 3)
    assert g.status("one").state == "ok" and g.status("one").warnings == []
    np.testing.assert_allclose(g.get("one.L"), model.predict(20.0, -10.0), rtol=1e-12)
    np.testing.assert_allclose(g.get("one.dL"), 0.001 * g.get("one.L"), rtol=1e-15)
    assert g.get("one.dL").shape == (3,) and g.get("many.dL").shape == (3, 3)
    np.testing.assert_allclose(g.get("many.dL")[0], g.get("one.dL"), rtol=1e-12)
    assert g.get("one.rmse_test") == model.evaluation.rmse_test_all
    assert g.get("one.rmse_train") == model.evaluation.rmse_train_all
    assert g.get("one.rmse_test") < g.get("one.rmse_linear_map")
    assert g.get("one.report") == model.report


def test_node_reads_data_relative_to_the_graph_file(load, tmp_path):
    rng = np.random.default_rng(8)
    a, b = rng.uniform(-90, 90, 60), rng.uniform(-90, 90, 60)
    L = known_polynomial(a, b)
    (tmp_path / "sub").mkdir()
    rows = "\n".join(",".join(f"{v:.17g}" for v in (a[i], b[i], *L[i])) for i in range(60))
    (tmp_path / "sub" / "mine.csv").write_text("alpha,beta,L1,L2,L3\n" + rows + "\n", encoding="utf-8")
    graph = tmp_path / "g.yaml"
    graph.write_text("flowgraph: 1\nnodes:\n  k: {type: kinematics.learned, params: "
                     "{data: sub/mine.csv, degree: 3, scale: 0.01, alpha: 10, beta: 200}}\n")
    g = load(graph)
    g.solve()
    st = g.status("k")
    assert st.state == "ok" and "extrapolating" in st.warnings[0]      # beta 200 is outside [-90, 90]
    np.testing.assert_allclose(g.get("k.L"), known_polynomial(10.0, 200.0), atol=1e-6)
    np.testing.assert_allclose(g.get("k.dL"), 0.01 * g.get("k.L"), rtol=1e-15)
    assert g.get("k.rmse_test") < 1e-9


def test_node_missing_data_is_a_node_error(load, tmp_path):
    shutil.copy(DATA_FILE, tmp_path / "here.csv")
    graph = tmp_path / "g.yaml"
    graph.write_text("flowgraph: 1\nnodes:\n  k: {type: kinematics.learned, params: {data: gone.csv}}\n")
    g = load(graph)
    g.solve()
    st = g.status("k")
    assert st.state == "error" and "training data not found" in st.message and "gone.csv" in st.message
