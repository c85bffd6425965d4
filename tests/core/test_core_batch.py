"""Eq. 3, the SE(3) exponential, the least squares and the three control laws over a leading batch
axis: what `cell sweep`'s batched kernel steps is what one case steps, case by case."""

import warnings

import numpy as np
import pytest
from scipy.linalg import expm

from cell.core.camera import interaction_matrix, interaction_matrix_px, load_camera
from cell.core.control import IBVS, PDSMC, SMC, AdaptiveGain, ibvs_twist, pdsmc_twist, pinv_apply, smc_twist
from cell.core.geometry import se3_exp, skew
from cell.core.target import Plate

CAM = load_camera("sim")
PLATE = Plate(0.10, 0.10)
RNG = np.random.default_rng(11)
B = 7


@pytest.fixture(autouse=True)
def _fresh_draws():
    """Each test draws from its own seeded generator: what it draws does not depend on which tests ran
    before it (in another order, or under mutmut, a shared generator gave another test another batch)."""
    global RNG
    RNG = np.random.default_rng(11)


def _views(n: int = B) -> tuple[np.ndarray, np.ndarray]:
    """Features (n, 8) px and true depths (n, 4) m of the plate seen from n cameras about 0.5 m away."""
    f, Z = [], []
    for _ in range(n):
        c_T_o = np.eye(4)
        c_T_o[:3, 3] = [*RNG.uniform(-0.05, 0.05, 2), RNG.uniform(0.3, 0.8)]
        f.append(PLATE.features_px(CAM, c_T_o))
        Z.append(PLATE.depths_m(c_T_o))
    return np.array(f), np.array(Z)


def _hat(V: np.ndarray) -> np.ndarray:
    M = np.zeros((4, 4))
    M[:3, :3] = skew(V[3:])
    M[:3, 3] = V[:3]
    return M


def test_eq3_over_a_batch_is_each_case_s_matrix():
    f, Z = _views()
    J = interaction_matrix_px(CAM, f, Z)
    assert J.shape == (B, 8, 6)
    for i in range(B):
        assert np.array_equal(J[i], interaction_matrix_px(CAM, f[i].reshape(4, 2), Z[i]))
    xy = CAM.normalize(f.reshape(-1, 2)).reshape(B, 8)
    L = interaction_matrix(xy, Z)
    assert L.shape == (B, 8, 6)
    scale = np.tile([CAM.fx_px, CAM.fy_px], 4)[:, None]
    assert np.allclose(J, scale * L, rtol=1e-13, atol=0)


def test_se3_exp_over_a_batch_is_the_matrix_exponential_of_each_twist():
    V = RNG.normal(size=(40, 6)) * RNG.choice([1e-7, 1e-5, 1e-3, 0.3, 2.0, 9.0], size=(40, 1))
    T = se3_exp(V, 0.1)
    assert T.shape == (40, 4, 4)
    for i, v in enumerate(V):  # small and large rotations in one batch: each gets its branch
        assert np.allclose(T[i], expm(_hat(v) * 0.1), rtol=0, atol=1e-12)
        assert np.allclose(T[i], se3_exp(v, 0.1), rtol=0, atol=1e-15)
    assert se3_exp(V[0], 0.1).shape == (4, 4)


def test_se3_exp_of_a_camera_holding_still_is_the_identity_with_no_0_by_0():
    # A zero twist (the camera holding still, every control step of a settled run) takes the series;
    # the closed forms' sin(th) / th must not be evaluated at th = 0 too (numpy warns of 0 / 0).
    V = np.zeros((3, 6))
    V[1] = [0.1, 0.0, 0.0, 0.0, 0.5, 0.0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        one, stack = se3_exp(np.zeros(6), 0.004), se3_exp(V, 0.004)
    assert np.array_equal(one, np.eye(4)) and np.array_equal(stack[0], np.eye(4))
    assert np.allclose(stack[1], expm(_hat(V[1]) * 0.004), rtol=0, atol=1e-15)


def test_project_over_a_batch_is_each_case_s_pixels():
    P = np.concatenate([RNG.uniform(-0.1, 0.1, (B, 4, 2)), RNG.uniform(0.3, 0.8, (B, 4, 1))], axis=2)
    P[3, 2, 2] = -0.2  # one corner behind its camera
    uv = CAM.project(P)
    assert uv.shape == (B, 4, 2)
    for i in range(B):
        assert np.array_equal(uv[i], CAM.project(P[i]), equal_nan=True)
    assert np.isnan(uv[3, 2]).all() and np.isfinite(np.delete(uv.reshape(-1, 2), 3 * 4 + 2, axis=0)).all()


def _jacobians(n: int = B) -> np.ndarray:
    f, Z = _views(n)
    return interaction_matrix_px(CAM, f, Z)


def test_pinv_apply_on_a_stack_is_each_case_s_minimum_norm_solution_even_where_j_is_singular():
    J = _jacobians()
    J[2] = interaction_matrix_px(CAM, np.tile([500.0, 520.0], 4), np.full(4, 0.5))  # four coincident corners
    r = RNG.normal(size=(B, 8)) * 30
    x = pinv_apply(J, r)
    for i in range(B):
        assert np.allclose(x[i], np.linalg.pinv(J[i]) @ r[i], rtol=0, atol=1e-9)
        assert np.allclose(x[i], pinv_apply(J[i], r[i]), rtol=0, atol=1e-9)
    assert np.linalg.matrix_rank(J[2]) < 6  # the singular case went by SVD, not a blown-up QR solve


def _errors() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return _jacobians(), RNG.normal(size=(B, 8)) * 20, RNG.normal(size=(B, 8)) * 5


def test_each_law_over_a_stack_is_its_twist_case_by_case():
    J, e, fdot = _errors()
    adaptive = AdaptiveGain(4.0, 0.4, 30.0)
    stacks = [
        smc_twist(J, e, fdot, 0.9, 0.01),
        ibvs_twist(J, e, 0.5),
        ibvs_twist(J, e, 0.0, adaptive),
        pdsmc_twist(J, e, fdot, 0.5, 0.02, 2.0, 50.0),
    ]
    for i in range(B):
        zero = np.zeros(8)
        one = [
            SMC(0.9, 0.01).twist(e[i], zero, fdot[i], J[i], 0.1),
            IBVS(0.5).twist(e[i], zero, zero, J[i], 0.1),
            IBVS(0.0, adaptive).twist(e[i], zero, zero, J[i], 0.1),
            pdsmc_twist(J[i], e[i], fdot[i], 0.5, 0.02, 2.0, 50.0),
        ]
        for stacked, single in zip(stacks, one):
            assert np.allclose(stacked[i], single, rtol=0, atol=1e-9)
    gains = [adaptive(float(np.max(np.abs(np.linalg.pinv(J[i]) @ e[i])))) for i in range(B)]
    # The draw gives the cases different adaptive gains, so one gain for the whole batch would have
    # failed the case-by-case comparison above.
    assert len(set(np.round(gains, 6))) >= 3


def test_the_laws_are_the_paper_s_equations():
    J, e, fdot = _errors()
    P = np.linalg.pinv(J)
    sgn = np.sign(e)
    assert np.allclose(
        smc_twist(J, e, fdot, 0.9, 0.01), (P @ (fdot - 0.9 * e - 0.01 * sgn)[..., None])[..., 0], atol=1e-9
    )  # eq. 11
    assert np.allclose(ibvs_twist(J, e, 0.5), -0.5 * (P @ e[..., None])[..., 0], atol=1e-9)  # eq. 5
    sigma = 0.5 * e + 0.02 * fdot
    want = -(P @ (sigma + 2.0 * np.clip(sigma / 50.0, -1, 1))[..., None])[..., 0]
    assert np.allclose(pdsmc_twist(J, e, fdot, 0.5, 0.02, 2.0, 50.0), want, atol=1e-9)


def test_pd_smc_keeps_each_case_s_previous_error_over_a_stack():
    J, e, _ = _errors()
    e2 = e + RNG.normal(size=e.shape)
    stacked = PDSMC(0.5, 0.02, 2.0, 50.0)
    zero = np.zeros((B, 8))
    first, second = stacked.twist(e, zero, zero, J, 0.1), stacked.twist(e2, zero, zero, J, 0.1)
    for i in range(B):
        one = PDSMC(0.5, 0.02, 2.0, 50.0)
        assert np.allclose(first[i], one.twist(e[i], zero[i], zero[i], J[i], 0.1), atol=1e-9)
        assert np.allclose(second[i], one.twist(e2[i], zero[i], zero[i], J[i], 0.1), atol=1e-9)
    assert not np.allclose(second, pdsmc_twist(J, e2, 0.0, 0.5, 0.02, 2.0, 50.0))  # the derivative term acted


@pytest.mark.parametrize("bad", [np.zeros((B, 8, 6)), np.ones((B, 8, 6))])
def test_pinv_apply_on_a_stack_of_rank_deficient_matrices_gives_finite_minimum_norm_twists(bad):
    r = RNG.normal(size=(B, 8))
    x = pinv_apply(bad, r)
    assert np.all(np.isfinite(x))
    assert np.allclose(x, (np.linalg.pinv(bad) @ r[..., None])[..., 0], atol=1e-9)


def _plate_j(corners_px, Z_m: float) -> np.ndarray:
    return interaction_matrix_px(CAM, np.asarray(corners_px, float), np.full(4, Z_m))


SQUARE = [[300.0, 200.0], [400.0, 210.0], [390.0, 300.0], [310.0, 290.0]]
EDGE_ON = [[100.0, 100.0], [200.0, 200.0], [300.0, 300.0], [400.0, 400.0]]  # the plate seen edge-on


def test_pinv_apply_on_a_stack_sends_an_edge_on_view_to_svd_whatever_j_s_scale():
    # Four collinear corners: J has rank 5, but QR leaves rounding (~1e-12), not 0, on R's diagonal.
    # Against the case's largest entry (3200, px units) it is far below QR_RANK_TOL; a tolerance that
    # ignores J's scale (divided by the largest instead of multiplied) lets it through to a QR solve.
    J = np.stack([_plate_j(SQUARE, 0.5), _plate_j(EDGE_ON, 0.5)])
    r = RNG.normal(size=(2, 8)) * 30
    x = pinv_apply(J, r)
    for i in range(2):
        assert np.allclose(x[i], np.linalg.pinv(J[i]) @ r[i], rtol=0, atol=1e-9)


def test_pinv_apply_decides_each_case_s_solver_from_that_case_alone():
    # A case's twist is bit for bit the same alone as in a stack, whatever its neighbours: beside an
    # edge-on view (rank 5, SVD), a view ten times closer (ten times J's scale) and a nearly edge-on one
    # far off (a corner 1e-5 px off the line: R's smallest diagonal entry 5e-9 of its own largest, so
    # QR, but 1e-10 of the closer view's). So a sweep's case does not depend on the batch it ran in.
    near_edge_on = [EDGE_ON[0], [200.0, 200.00001], *EDGE_ON[2:]]
    J = np.stack([_plate_j(SQUARE, 0.5), _plate_j(EDGE_ON, 0.5), _plate_j(SQUARE, 0.05), _plate_j(near_edge_on, 2.0)])
    r = RNG.normal(size=(4, 8)) * 30
    x = pinv_apply(J, r)
    for i in range(4):
        assert np.array_equal(x[i], pinv_apply(J[i : i + 1], r[i : i + 1])[0]), i
