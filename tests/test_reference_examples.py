"""Reference values: Table 1 of Roa & Suarez (2015) and the grasp examples of the lecture notes."""

import numpy as np
import pytest

from dexgen.mechanics.closure import form_closure
from dexgen.mechanics.contacts import ContactModel, grasp_matrix, primitive_wrenches
from dexgen.mechanics.hull import affine_ranks, epsilon_reference, hull_measures
from dexgen.mechanics.measures import q_agp, q_dcc, q_gii, q_msv, q_sgp, q_vew

FRICTIONLESS = ContactModel("frictionless")
# 4 cm x 2 cm rectangle centred at the origin, lengths in cm: 21 points per long side, 11 per short.
XS = np.round(np.linspace(-2.0, 2.0, 21), 9)
YS = np.round(np.linspace(-1.0, 1.0, 11), 9)
NORMALS = np.array([(0, 1), (0, -1), (1, 0), (-1, 0)], dtype=float)  # bottom, top, left, right


def rectangle_grasp(x_bottom, x_top, y_left, y_right):
    pts = np.array([(x_bottom, -1), (x_top, 1), (-2, y_left), (2, y_right)], dtype=float)
    return pts, NORMALS.copy()


@pytest.fixture(scope="module")
def all_grasps():
    """Every grasp with one finger per side (21 * 21 * 11 * 11 = 53,361) and its epsilon/volume."""
    grid = np.array(np.meshgrid(XS, XS, YS, YS, indexing="ij")).reshape(4, -1).T
    pts = np.stack([rectangle_grasp(*g)[0] for g in grid])
    nrm = np.broadcast_to(NORMALS, pts.shape)
    w = primitive_wrenches(pts, nrm, 0.0, FRICTIONLESS)[:, :, 0, :]  # (B, 4, 3), rho = 1
    full = affine_ranks(w) == 3
    res = np.array([hull_measures(wb, True) if f else (0.0, False, 0.0) for wb, f in zip(w, full)])
    return grid, res


def measures_row(grasp):
    pts, nrm = rectangle_grasp(*grasp)
    g = grasp_matrix(pts, nrm, FRICTIONLESS)
    w = primitive_wrenches(pts, nrm, 0.0, FRICTIONLESS)
    eps, _, vol = hull_measures(w.reshape(-1, 3))
    return {
        "msv": q_msv(g), "vew": q_vew(g, squared=True), "gii": q_gii(g), "sgp": q_sgp(pts),
        "agp": q_agp(pts), "dcc": q_dcc(pts, [0, 0]), "lrw": eps, "vop": vol,
    }


TABLE_ROWS = {
    "lrw": {"msv": 1.4142, "vew": 16, "gii": 0.7071, "sgp": 0.6257, "agp": 2, "dcc": 0,
            "lrw": 0.4472, "vop": 1.3333},
    "vop": {"msv": 1.4142, "vew": 40, "gii": 0.4472, "sgp": 1, "agp": 0, "dcc": 0,
            "lrw": 0.3162, "vop": 2},
}


def test_force_closure_count(all_grasps):
    _, res = all_grasps
    assert int(res[:, 1].sum()) == 23100  # "23,100 of which are force closure grasps"


@pytest.mark.parametrize("criterion,column", [("lrw", 0), ("vop", 2)])
def test_table1_optimal_rows(all_grasps, criterion, column):
    grid, res = all_grasps
    best = res[:, column].max()
    optimal = grid[np.isclose(res[:, column], best, rtol=1e-9)]
    assert len(optimal) == 2  # "two optimal symmetrical grasps"
    for grasp in optimal:
        row = measures_row(grasp)
        for key, printed in TABLE_ROWS[criterion].items():
            decimals = 4 if isinstance(printed, float) else 0
            assert round(float(row[key]), decimals) == pytest.approx(printed, abs=1e-9), key


def test_lecture_frictionless_four_contacts_not_force_closure():
    pts = np.array([[1, 0.5], [0, -1], [-1, -0.5], [0, 1]], dtype=float)
    nrm = np.array([[-1, 0], [0, 1], [1, 0], [0, -1]], dtype=float)
    w = primitive_wrenches(pts, nrm, 0.0, FRICTIONLESS)
    eps, fc = epsilon_reference(w)
    assert not fc and eps == 0.0
    assert not form_closure(pts, nrm)
    # All the torques have one sign: nothing resists the opposite rotation.
    assert np.all(w[:, 0, 2] >= 0)


def test_lecture_two_hard_fingers_mu_one_force_closure():
    pts = np.array([[2, 1], [-2, 0]], dtype=float)
    nrm = np.array([[-1, 0], [1, 0]], dtype=float)
    w = primitive_wrenches(pts, nrm, 1.0, ContactModel("hard"))
    # The lecture's edge wrenches, before its normalisation by 1/sqrt(2).
    expected = {(-1, -1, -1), (-1, 1, 3), (1, -1, 2), (1, 1, -2)}
    assert {tuple(np.round(v, 9)) for v in w.reshape(-1, 3)} == expected
    eps, fc = epsilon_reference(w)
    assert fc and eps > 0
    # With too little friction the connecting line leaves the cones (tan = 1/4).
    assert not epsilon_reference(primitive_wrenches(pts, nrm, 0.2, ContactModel("hard")))[1]
