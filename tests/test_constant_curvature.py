"""The constant-curvature model (nodes/_curvature.py) and its node kinematics.constant_curvature.

Ground truth is derived by hand from the arc geometry in the module docstring (Webster and Jones
2010): a pure bend toward a tendon shortens it by d theta; a quarter circle of length s ends at
(2 s / pi)(1, 0, 1) with its tangent along +x.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import flowgraph
from flowgraph import GraphValidationError
from flowgraph_nodes.robot.curvature import (ConstantCurvature, arc_frame, arc_position, arc_through, fit_tendons, sinc,
                              tendon_dL)
from flowgraph_nodes.live.mockboard import Kinematics

S0, D = 0.15, 0.05
SIGMA = np.radians([0.0, 120.0, 240.0])


def wrap(angle):
    """An angle difference into (-pi, pi]."""
    return np.angle(np.exp(1j * np.asarray(angle)))


@pytest.fixture
def cc():
    return ConstantCurvature()


@pytest.fixture(scope="module")
def cases():
    """1000 random configurations: bends in (0.01, pi - 0.01), all directions, lengths 0.05..0.3 m."""
    rng = np.random.default_rng(7)
    n = 1000
    return rng.uniform(0.01, math.pi - 0.01, n), rng.uniform(-math.pi, math.pi, n), rng.uniform(0.05, 0.3, n)


# ---------------------------------------------------------------------------------- forward map
@pytest.mark.parametrize("k", [0, 1, 2])
@pytest.mark.parametrize("theta", [0.05, 0.4, 1.3])
def test_pure_bend_toward_a_tendon_shortens_it_by_d_theta(cc, k, theta):
    dL = cc.forward(theta, SIGMA[k]).dL
    expected = np.full(3, D * theta / 2)
    expected[k] = -D * theta
    np.testing.assert_allclose(dL, expected, rtol=0, atol=1e-15)


def test_quarter_circle(cc):
    for s in (0.1, 0.15, 0.4):
        c = cc.forward(math.pi / 2, 0.0, s)
        np.testing.assert_allclose(c.position, 2 * s / math.pi * np.array([1.0, 0.0, 1.0]), atol=1e-15)
        np.testing.assert_allclose(c.frame[:, 2], [1.0, 0.0, 0.0], atol=1e-15)
        np.testing.assert_allclose(c.frame[:, 1], [0.0, 1.0, 0.0], atol=1e-15)   # the bending axis stays
        np.testing.assert_allclose(c.frame[:, 0], [0.0, 0.0, -1.0], atol=1e-15)


def test_bend_toward_plus_y_moves_the_tip_toward_plus_y(cc):
    c = cc.forward(math.pi / 2, math.pi / 2)
    np.testing.assert_allclose(c.position, 2 * S0 / math.pi * np.array([0.0, 1.0, 1.0]), atol=1e-15)


def test_straight_segment(cc):
    c = cc.forward(0.0, 1.234)
    assert c.position.tolist() == [0.0, 0.0, S0]
    np.testing.assert_array_equal(c.frame, np.eye(3))
    assert c.dL.tolist() == [0.0, 0.0, 0.0]
    assert c.reachable and c.reason == "" and c.error == 0


@pytest.mark.parametrize("phi", [0.0, 0.7, -2.9])
def test_theta_to_zero_is_continuous(cc, phi):
    # theta = 1e-9 moves the tip by s theta / 2 = 7.5e-11 m, so it differs from theta = 0 by exactly
    # the first-order terms: p'(0) = (s / 2)(cos phi, sin phi, 0), R'(0) = skew about (-sin phi, cos phi, 0),
    # dL'(0) = -d cos(phi - sigma_i); what is left must be below 1e-12
    h = 1e-9
    a, b = cc.forward(h, phi), cc.forward(0.0, phi)
    u = np.array([math.cos(phi), math.sin(phi), 0.0])
    dR = np.zeros((3, 3))
    dR[:, 2], dR[2, :2] = u, -u[:2]
    np.testing.assert_allclose(a.position - b.position, h * S0 / 2 * u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.frame - b.frame, h * dR, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.dL - b.dL, -h * D * np.cos(phi - SIGMA), rtol=0, atol=1e-12)
    # tinier bends agree with straight to 1e-12 outright, and nothing blows up at or near zero
    np.testing.assert_allclose(cc.forward(1e-13, phi).position, b.position, rtol=0, atol=1e-12)
    assert np.all(np.isfinite(cc.forward(np.array([0.0, 1e-300, 1e-20, 1e-5]), phi).position))


def test_sinc_series_meets_the_closed_form():
    x = np.array([9.99e-5, 1.001e-4])
    np.testing.assert_allclose(sinc(x), np.sin(x) / x, rtol=1e-16, atol=0)
    assert sinc(0.0) == 1.0


def test_frame_is_a_rotation(cc, cases):
    theta, phi, _ = cases
    R = cc.forward(theta, phi).frame
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-14)


def test_frame_is_rz_ry_rz():
    theta, phi = 0.8, 2.1

    def rz(a):
        return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])

    ry = np.array([[math.cos(theta), 0, math.sin(theta)], [0, 1, 0], [-math.sin(theta), 0, math.cos(theta)]])
    np.testing.assert_allclose(arc_frame(theta, phi), rz(phi) @ ry @ rz(-phi), atol=1e-15)


def test_tip_tangent_is_the_frame_z_column(cc, cases):
    # along an arc of fixed curvature kappa the tip moves along the frame's z axis
    theta, phi, s = (c[:50] for c in cases)
    kappa, h = theta / s, 1e-6
    ahead = arc_position(kappa * (s + h), phi, s + h)
    behind = arc_position(kappa * (s - h), phi, s - h)
    np.testing.assert_allclose((ahead - behind) / (2 * h), arc_frame(theta, phi)[..., 2], atol=1e-8)


def test_arc_length_change_adds_to_every_tendon(cc):
    np.testing.assert_allclose(cc.forward(0.0, 0.0, S0 + 0.01).dL, [0.01] * 3, atol=1e-17)
    np.testing.assert_allclose(tendon_dL(0.2, 0.0, S0 - 0.002, S0, D), D * 0.2 * np.array([-1, 0.5, 0.5]) - 0.002,
                               atol=1e-17)


def test_linear_map_structure_of_the_data_readme(cc):
    # the README's map L = (a / 1.5, b / 1.732 - a / 3, -b / 1.732 - a / 3) is 2/3 (a cos s_i + b sin s_i);
    # the model's dL with alpha, beta in degrees is -d pi / 180 (a cos s_i + b sin s_i): a constant ratio
    rng = np.random.default_rng(3)
    a, b = rng.uniform(-60, 60, 200), rng.uniform(-60, 60, 200)
    dL = cc.from_angles(np.radians(a), np.radians(b)).dL
    L = np.stack([a / 1.5, b / math.sqrt(3) - a / 3, -b / math.sqrt(3) - a / 3], axis=-1)
    np.testing.assert_allclose(dL, -(D * math.pi / 180) / (2 / 3) * L, rtol=1e-12, atol=1e-15)
    # and with the README's rounded 1.732 the same to its rounding
    L_readme = np.stack([a / 1.5, b / 1.732 - a / 3, -b / 1.732 - a / 3], axis=-1)
    np.testing.assert_allclose(dL, -(D * math.pi / 180) * 1.5 * L_readme, rtol=0, atol=2e-5 * np.abs(dL).max())


def test_alpha_beta_are_the_bend_vector(cc):
    c = cc.forward(0.5, math.pi / 3)
    assert c.alpha == pytest.approx(0.5 * 0.5) and c.beta == pytest.approx(0.5 * math.sqrt(3) / 2)


# ---------------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("extensible", [False, True])
def test_from_tendons_inverts_forward(cases, extensible):
    theta, phi, s = cases
    cc = ConstantCurvature(extensible=extensible)
    s = s if extensible else np.full_like(s, S0)
    back = cc.from_tendons(cc.forward(theta, phi, s).dL)
    np.testing.assert_allclose(back.theta, theta, atol=1e-12)
    np.testing.assert_allclose(wrap(back.phi - phi), 0, atol=1e-10)
    np.testing.assert_allclose(back.s, s, atol=1e-15)
    assert np.all(back.reachable) and np.all(back.error < 1e-15)


def test_from_tendons_inextensible_drops_the_common_mode(cc):
    pure = cc.forward(0.3, 0.4).dL
    back = cc.from_tendons(pure - 0.003)             # all three pulled in by 3 mm: pretension
    assert back.theta == pytest.approx(0.3) and back.phi == pytest.approx(0.4) and back.s == S0
    np.testing.assert_allclose(back.dL, pure, atol=1e-16)
    assert back.error < 1e-15


def test_from_tendons_general_angles_and_residual():
    angles = np.radians([10.0, 100.0, 170.0, 260.0, 300.0])
    cc = ConstantCurvature(tendon_angles=tuple(angles), extensible=True)
    c = cc.forward(0.7, -1.1, 0.17)
    back = cc.from_tendons(c.dL)
    assert (back.theta, back.phi, back.s) == pytest.approx((0.7, -1.1, 0.17), abs=1e-12)
    noisy = c.dL + np.array([1, -1, 1, -1, 0]) * 1e-4
    assert cc.from_tendons(noisy).error > 1e-5


def test_from_angles_inverts(cc, cases):
    theta, phi, _ = cases
    c = cc.forward(theta, phi)
    back = cc.from_angles(c.alpha, c.beta)
    np.testing.assert_allclose(back.theta, theta, atol=1e-14)
    np.testing.assert_allclose(back.position, c.position, atol=1e-15)
    np.testing.assert_allclose(back.dL, c.dL, atol=1e-15)


@pytest.mark.parametrize("extensible", [False, True])
def test_from_target_inverts_forward(cases, extensible):
    theta, phi, s = cases
    cc = ConstantCurvature(extensible=extensible)
    s = s if extensible else np.full_like(s, S0)
    back = cc.from_target(cc.forward(theta, phi, s).position)
    assert np.all(back.reachable) and set(np.asarray(back.reason).ravel()) == {""}
    np.testing.assert_allclose(back.theta, theta, atol=1e-12)
    np.testing.assert_allclose(wrap(back.phi - phi), 0, atol=1e-12)
    np.testing.assert_allclose(back.s, s, atol=1e-15)
    assert np.all(back.error < 1e-15)


def test_from_target_on_the_axis_and_near_it():
    theta, phi, s = arc_through([0.0, 0.0, 0.2])
    assert (theta, phi, s) == (0.0, 0.0, 0.2)
    theta, _, s = arc_through([1e-12, 0.0, 0.2])     # s = pz as theta -> 0
    assert s == pytest.approx(0.2, abs=1e-15) and theta == pytest.approx(1e-11, rel=1e-9)


# ------------------------------------------------------------------------------------ reachability
@pytest.mark.parametrize("target, words", [
    ([0.0, 0.0, -0.1], "below the base"),
    ([0.0, 0.0, 0.0], "below the base"),
    ([0.05, 0.0, -0.1], "beyond max_bend"),
    ([0.0, 0.0, 0.3], "inextensible"),
    ([0.3, 0.1, 0.05], "inextensible"),
])
def test_unreachable_targets_say_why(cc, target, words):
    c = cc.from_target(target)
    assert not c.reachable and words in c.reason
    assert c.error == pytest.approx(np.linalg.norm(c.position - np.asarray(target)), abs=1e-15)
    assert c.error > 0.01 and c.s == S0


def test_nearest_reachable_tip_of_an_inextensible_segment(cc):
    # straight above: the nearest fixed-length tip is the straight one, 0.15 m short of 0.3 m
    c = cc.from_target([0.0, 0.0, 0.3])
    assert c.error == pytest.approx(0.15, abs=1e-12) and c.theta == pytest.approx(0.0, abs=1e-6)
    # the base itself: the closest fixed-length tip is the half circle's, at the chord 2 s0 / pi
    assert cc.from_target([0.0, 0.0, 0.0]).error == pytest.approx(2 * S0 / math.pi, abs=1e-12)
    # a target just off the surface, along the surface normal: the nearest tip is where it came from
    tip = cc.forward(1.0, 0.3)
    u = np.array([math.cos(0.3), math.sin(0.3), 0.0])
    h = 1e-4
    ahead, behind = cc.forward(1.0 + h, 0.3).position, cc.forward(1.0 - h, 0.3).position
    tangent = (ahead - behind) / np.linalg.norm(ahead - behind)            # along the family
    normal = np.cross(np.cross(u, [0, 0, 1.0]), tangent)                   # in the bending plane
    near = cc.from_target(tip.position + 0.002 * normal)
    assert not near.reachable and near.error == pytest.approx(0.002, rel=1e-6)
    assert near.theta == pytest.approx(1.0, abs=1e-6)


@pytest.mark.slow
def test_nearest_matches_a_dense_scan(cc):
    rng = np.random.default_rng(11)
    p = rng.uniform(-0.3, 0.3, (200, 3))
    got = cc.from_target(p).error
    t = np.linspace(0.0, math.pi, 100_001)
    q_r, q_z = S0 * (1 - np.cos(t[1:])) / t[1:], S0 * np.sin(t[1:]) / t[1:]
    q_r, q_z = np.r_[0.0, q_r], np.r_[S0, q_z]
    r = np.hypot(p[:, 0], p[:, 1])
    scan = np.min(np.hypot(r[:, None] - q_r, p[:, 2, None] - q_z), axis=1)
    assert np.all(got <= scan + 1e-12) and np.all(got >= scan - 1e-7)


def test_extensible_reach_is_a_cone_of_bends():
    cc = ConstantCurvature(extensible=True, max_bend=math.pi / 2)
    ok = cc.from_target([0.1, 0.0, 0.1])               # a quarter circle: theta = 90 deg
    assert ok.reachable and ok.theta == pytest.approx(math.pi / 2) and ok.s == pytest.approx(0.05 * math.pi)
    far = cc.from_target([0.2, 0.0, 0.05])             # needs more bend: nearest on the 45 deg boundary ray
    assert not far.reachable and "beyond max_bend" in far.reason
    assert far.error == pytest.approx(abs(0.2 - 0.05) / math.sqrt(2), abs=1e-12)


def test_forward_flags_too_much_bend():
    c = ConstantCurvature(max_bend=1.0).forward(np.array([0.5, 1.5]), 0.0)
    assert c.reachable.tolist() == [True, False] and c.reason[1] == "bend beyond max_bend"


@pytest.mark.parametrize("kwargs, words", [
    ({"length": 0.0}, "length"), ({"tendon_radius": -1.0}, "tendon_radius"), ({"max_bend": 0.0}, "max_bend"),
    ({"tendon_angles": (0.0, 1.0)}, "at least 3"), ({"tendon_angles": (0.0, math.pi, 0.0)}, "one line"),
])
def test_bad_model_parameters(kwargs, words):
    with pytest.raises(ValueError, match=words):
        ConstantCurvature(**kwargs)


def test_wrong_shapes(cc):
    with pytest.raises(ValueError, match="expected 3 tendon length changes"):
        cc.from_tendons([0.0, 0.0])
    with pytest.raises(ValueError, match="3 coordinates"):
        cc.from_target([0.0, 0.1])


# -------------------------------------------------------------------------------------- batches
def test_batch_equals_a_loop_of_scalar_calls(cc):
    rng = np.random.default_rng(5)
    theta, phi = rng.uniform(0, 3, (4, 5)), rng.uniform(-3, 3, (4, 5))
    targets = rng.uniform(-0.2, 0.2, (4, 5, 3))
    batch_f, batch_t = cc.forward(theta, phi), cc.from_target(targets)
    batch_d = cc.from_tendons(batch_f.dL)
    assert batch_f.frame.shape == (4, 5, 3, 3) and batch_t.reason.shape == (4, 5)
    for i in range(4):
        for j in range(5):
            one_f, one_t = cc.forward(theta[i, j], phi[i, j]), cc.from_target(targets[i, j])
            one_d = cc.from_tendons(one_f.dL)
            for field in ("position", "frame", "dL", "alpha", "beta", "theta", "phi", "s"):
                np.testing.assert_allclose(getattr(batch_f, field)[i, j], getattr(one_f, field), atol=1e-15)
                np.testing.assert_allclose(getattr(batch_d, field)[i, j], getattr(one_d, field), atol=1e-15)
                np.testing.assert_allclose(getattr(batch_t, field)[i, j], getattr(one_t, field), atol=1e-12)
            assert batch_t.reachable[i, j] == one_t.reachable and batch_t.reason[i, j] == one_t.reason
            assert batch_t.error[i, j] == pytest.approx(one_t.error, abs=1e-12)


def test_fit_tendons_is_vectorised():
    dL = tendon_dL(np.array([0.1, 0.2]), np.array([0.0, 1.0]), S0, S0, D)
    theta, phi, e, res = fit_tendons(dL, D)
    assert theta.shape == phi.shape == e.shape == res.shape == (2,)
    np.testing.assert_allclose(theta, [0.1, 0.2], atol=1e-15)
    np.testing.assert_allclose(phi, [0.0, 1.0], atol=1e-14)
    np.testing.assert_allclose(e, 0.0, atol=1e-17)


# ------------------------------------------------------------------------------- mock board
@pytest.mark.parametrize("steps", [[0, 0, 0], [-400, 200, 200], [300, -120, 45], [500, 500, 500], [-9000, 0, 0]])
def test_mock_board_kinematics_agrees(steps):
    kin = Kinematics()
    pos, direction = kin.tip(steps)
    dL = np.asarray(steps, float) / 3200 * 2 * math.pi * 0.01
    c = ConstantCurvature(extensible=True).from_tendons(dL)
    np.testing.assert_allclose(pos, c.position, atol=1e-15)
    np.testing.assert_allclose(direction, c.frame[:, 2], atol=1e-15)
    # and the mock's own closed form: the bend vector -(2/3) sum (dL_i - m)(cos, sin) / d
    m = dL.mean()
    bx = -(2 / 3) * np.dot(dL - m, np.cos(SIGMA)) / D
    by = -(2 / 3) * np.dot(dL - m, np.sin(SIGMA)) / D
    np.testing.assert_allclose([c.alpha, c.beta], [bx, by], atol=1e-14)
    assert c.s == pytest.approx(S0 + m)


# ------------------------------------------------------------------------------------ the node
def test_node_modes_agree_in_degrees(load):
    g = load("""
        nodes:
          b: {type: kinematics.constant_curvature, params: {bend: 60, direction: 120}}
          a: {type: kinematics.constant_curvature, params: {mode: angles}, in: {alpha: b.alpha, beta: b.beta}}
          t: {type: kinematics.constant_curvature, params: {mode: tendons}, in: {dL: b.dL}}
          p: {type: kinematics.constant_curvature, params: {mode: target}, in: {target: b.position}}
        """)
    g.solve()
    assert g.get("b.alpha") == pytest.approx(60 * math.cos(math.radians(120)))
    assert g.get("b.beta") == pytest.approx(60 * math.sin(math.radians(120)))
    # a bend toward tendon 1 (at 120 deg) shortens it by d theta
    np.testing.assert_allclose(g.get("b.dL"), D * math.radians(60) * np.array([0.5, -1.0, 0.5]), atol=1e-15)
    for n in "atp":
        assert g.status(n).state == "ok" and g.status(n).warnings == []
        assert g.get(f"{n}.bend") == pytest.approx(60) and g.get(f"{n}.direction") == pytest.approx(120)
        np.testing.assert_allclose(g.get(f"{n}.position"), g.get("b.position"), atol=1e-15)
        assert g.get(f"{n}.reachable") is True and g.get(f"{n}.length") == pytest.approx(S0)


def test_node_unreachable_target_warns(load):
    g = load("""
        nodes:
          p: {type: kinematics.constant_curvature, params: {mode: target, target: [0, 0, -0.1]}}
        """)
    g.solve()
    st = g.status("p")
    assert st.state == "ok" and g.get("p.reachable") is False
    assert "below the base" in g.get("p.reason") and "below the base" in st.warnings[0]
    assert g.get("p.error") > 0.1


def test_node_batches(load):
    g = load("""
        nodes:
          b: {type: kinematics.constant_curvature, params: {bend: [0, 30, 90], direction: 0, extensible: true}}
        """)
    g.solve()
    assert g.get("b.position").shape == (3, 3) and g.get("b.frame").shape == (3, 3, 3)
    np.testing.assert_allclose(g.get("b.position")[2], 2 * S0 / math.pi * np.array([1, 0, 1]), atol=1e-15)


def test_node_inputs_follow_the_mode():
    with pytest.raises(GraphValidationError, match="target"):
        flowgraph.load("flowgraph: 1\nnodes:\n  b: {type: kinematics.constant_curvature, params: {target: [0, 0, 1]}}\n")
