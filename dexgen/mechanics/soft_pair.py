"""Exact, batched Ferrari-Canny epsilon for grasps with two soft-finger contacts.

The wrench space is the common-power-source one (``power="sum"`` of :mod:`dexgen.mechanics.hull`):
``P = conv(piece_1 u piece_2)``, where ``piece_i`` are the ``2 m`` primitive wrenches of contact
``i`` under the soft-finger prism model of :func:`dexgen.mechanics.contacts.primitive_wrenches`
(``ContactModel(kind="soft", torsion=gamma, dexnet=False)``). The answer equals the qhull reference
:func:`dexgen.mechanics.hull.epsilon_reference` to rounding, but no hull is built in the fast path.

Method
------
Each piece is an affine image ``x = a_i + D_i q`` of the standard prism ``Q`` with vertices
``q = (cos t_j, sin t_j, +1)`` (indices ``j < m``) and ``(cos t_j, sin t_j, -1)`` (indices
``m + j``), ``t_j = 2 pi j / m``: ``a_i`` is the contact's normal wrench, the first two columns of
``D_i`` (6 x 3) its friction directions and the third its torsion wrench. Let ``n_F . q <= o_F`` be
the ``m + 2`` facets of ``Q`` (top, bottom, ``m`` sides).

The two 3-flats ``aff(piece_i)`` meet projectively in one point: the null vector
``zh = (q_1, q_2, h)`` of ``N = [D_1, -D_2, a_1 - a_2]`` (6 x 7, rank 6 when ``P`` is
full-dimensional), i.e. ``a_1 h + D_1 q_1 = a_2 h + D_2 q_2``. For physical soft contacts ``h = 0``
always: ``D_1`` and ``D_2`` share a direction (a twist with angular part along ``n_1 x n_2`` is
reciprocal to every friction and torsion wrench of both contacts), so the flats are skew, unlike
generic 3-flats in R^6, which meet in a point (``h != 0``); both cases are handled alike. Write
``d_iF = h o_F - n_F . q_i`` (the side of facet F of piece i that ``zh`` lies on). Every facet of
``P`` meets each piece in a face, and the two faces span a 5-flat. When no ``d_iF`` vanishes
(general position) this leaves exactly these facets of ``P``:

* ``(F, G)``, a 2-face of each piece, whenever ``sign d_1F == sign d_2G``;
* ``(E, piece_2)`` for an edge ``E = F n F'`` of piece 1 on the silhouette seen from ``zh``
  (``sign d_1F != sign d_1F'``), and symmetrically ``(piece_1, E)``.

A facet normal ``g`` restricted to piece i is ``kappa_i n_F`` with ``kappa_i >= 0``, so
``g^T N = psi`` with ``psi = kappa_1 (n_F, 0, -o_F) + kappa_2 (0, -n_G, o_G)``. It is solvable iff
``psi . zh = 0``, i.e. ``kappa_1 d_1F = kappa_2 d_2G``, which gives the sign rules above and the
closed form ``g = e_1F + e_2G`` with ``e_1F = pinv(N)^T (n_F, 0, -o_F) / d_1F`` and
``e_2G = pinv(N)^T (0, -n_G, o_G) / d_2G`` (``sign(d_F) e_F + sign(d_F') e_F'`` for an edge). The
offset is read off the facet's vertices (edge facets: the other piece's centre), so the distance
of the wrench origin is ``sign(d_1F) (g . x_v) / |g|``. All of this is three tiny SVDs per grasp and
a few batched products on ``(B, m + 2, m + 2, 6)`` arrays; no hull, no side tests.

Grasps outside general position go to the qhull reference (``fast`` is False for them): non-finite
input, wrench sets that are not such prisms (``m < 3``), ill-conditioned ``D_i`` (torsion or
friction 0 or tiny, ``cond > COND_MAX``) or ``N`` (``P`` flat or nearly so, ``COND_MAX_N``), and
``|d_iF|`` within ``D_TOL`` of zero (e.g. exactly antipodal contacts, whose common direction is the
torsion axis, parallel to every side face). Opposite normals, the image sampler's pairs on two
parallel faces, take a second closed form (``_parallel_block``, exact for exactly opposite normals;
for normals up to ``PARALLEL_TOL`` off opposite within ``PARALLEL_TOL |tau|`` of the exact value,
tens of times below any threshold delta). Force closure uses the convention of
:mod:`dexgen.mechanics.hull`: the smallest facet distance must exceed ``FC_TOL * max_i |w_i|``,
else epsilon is 0.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from functools import cache

import numpy as np

from dexgen.mechanics.hull import FC_TOL, epsilon_reference

#: Grasps evaluated per vectorised block (bounds the memory to about 10 MB per block for m = 8).
CHUNK = 1024
#: Largest 2-norm condition number of a contact's prism directions ``D_i`` (6 x 3).
COND_MAX = 1e6
#: Largest condition number of the column-scaled ``N = [D_1, -D_2, a_1 - a_2]`` (6 x 7).
COND_MAX_N = 1e4
#: Smallest relative size of a facet value ``d`` of the common point ``zh`` (general position).
D_TOL = 1e-9
#: Largest deviation (relative to ``max |w|``) of the input from an exact prism image.
STRUCT_TOL = 1e-10
#: Opposite normals: largest |tau_1 + tau_2| / |tau_1| for the prism-over-Q path. Pairs found
#: in a depth image on two parallel faces are opposite to ~1e-7 (rounding in the contact
#: normals); below 1e-6 they take that path instead of qhull (~10 ms each) at an error of at
#: most PARALLEL_TOL |tau| (~1e-9 here, against thresholds of ~1e-3).
PARALLEL_TOL = 1e-6


@cache
def _prism(m: int) -> tuple[np.ndarray, ...]:
    """Combinatorics of the standard prism ``Q`` with ``2 m`` vertices.

    Returns ``cos t_j, sin t_j`` (m,), facet normals (m + 2, 3), facet offsets (m + 2,), one
    vertex index per facet (m + 2,) and the edges as pairs of facet indices (3 m, 2). Facet 0 is
    the top (vertices ``0..m-1``), 1 the bottom, ``2 + j`` the side through vertices ``j, j + 1``.
    """
    theta = 2.0 * np.pi * np.arange(m) / m
    half = theta + np.pi / m
    normals = np.zeros((m + 2, 3))
    normals[0, 2], normals[1, 2] = 1.0, -1.0
    normals[2:, 0], normals[2:, 1] = np.cos(half), np.sin(half)
    offsets = np.r_[1.0, 1.0, np.full(m, np.cos(np.pi / m))]
    vertex = np.r_[0, m, np.arange(m)]
    j = np.arange(m)
    edges = np.concatenate(
        [
            np.stack([np.zeros(m, int), 2 + j], 1),  # top edges j, j + 1
            np.stack([np.ones(m, int), 2 + j], 1),  # bottom edges m + j, m + j + 1
            np.stack([2 + (j - 1) % m, 2 + j], 1),  # vertical edges j, m + j
        ]
    )
    for arr in (theta, normals, offsets, vertex, edges):
        arr.setflags(write=False)
    return np.cos(theta), np.sin(theta), normals, offsets, vertex, edges


def _validate(wrenches: np.ndarray) -> np.ndarray:
    w = np.asarray(wrenches, dtype=np.float64)
    if w.ndim != 4 or w.shape[1] != 2 or w.shape[3] != 6 or w.shape[2] % 2 or w.shape[2] < 2:
        raise ValueError(f"wrenches must be (B, 2, 2m, 6) soft-finger primitives, got {w.shape}")
    return w


def _fast_block(w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The closed-form epsilon of one block ``w : (B, 2, 2m, 6)``.

    Returns ``eps (B,)``, ``force_closure (B,)`` and ``ok (B,)``; the first two are meaningful only
    where ``ok`` (general position) holds.
    """
    bsz, _, k, _ = w.shape
    m = k // 2
    if m < 3 or bsz == 0:  # a 2-gon "prism" is flat: always the reference
        return np.zeros(bsz), np.zeros(bsz, bool), np.zeros(bsz, bool)
    cos_t, sin_t, normals, offsets, vertex, edges = _prism(m)
    finite = (np.abs(w) < 1e150).all(axis=(1, 2, 3))  # also rejects NaN; no overflow below
    w = np.where(finite[:, None, None, None], w, 0.0)
    scale = np.sqrt(np.einsum("bijx,bijx->bij", w, w).max(axis=(1, 2)))  # max |w_i|, (B,)

    # The prism parameters a_i, D_i of each contact, and a check that the input is such a prism.
    mid = 0.5 * (w[:, :, :m] + w[:, :, m:])  # (B, 2, m, 6): a + A (cos t_j, sin t_j)
    tors = 0.5 * (w[:, :, :m] - w[:, :, m:])  # (B, 2, m, 6): the torsion wrench, constant in j
    centre = mid.mean(axis=2)  # (B, 2, 6)
    b = tors.mean(axis=2)
    dc = (2.0 / m) * np.einsum("j,bijx->bix", cos_t, mid)
    ds = (2.0 / m) * np.einsum("j,bijx->bix", sin_t, mid)
    recon = centre[:, :, None] + cos_t[:, None] * dc[:, :, None] + sin_t[:, None] * ds[:, :, None]
    resid = np.maximum(
        np.abs(mid - recon).max(axis=(1, 2, 3)), np.abs(tors - b[:, :, None]).max(axis=(1, 2, 3))
    )
    ok = finite & (scale > 0) & (resid <= STRUCT_TOL * scale)

    # The two 3-flats: directions D_i (B, 2, 6, 3), both of full rank.
    dmat = np.stack([dc, ds, b], axis=-1)
    sv = np.linalg.svd(dmat, compute_uv=False)  # (B, 2, 3)
    ok &= (sv[..., -1] * COND_MAX > sv[..., 0]).all(axis=1)

    # N = [D_1, -D_2, a_1 - a_2] (B, 6, 7), columns scaled to unit norm. Its null vector is the
    # homogeneous common point zh = (q_1, q_2, h) of the two flats: a point z = a_i + D_i q_i / h
    # when h != 0, the common direction D_1 q_1 = D_2 q_2 when h = 0 (the usual, skew case).
    nmat = np.concatenate([dmat[:, 0], -dmat[:, 1], (centre[:, 0] - centre[:, 1])[..., None]], -1)
    cnorm = np.sqrt(np.einsum("bxc,bxc->bc", nmat, nmat))
    cnorm = np.where(ok[:, None] & (cnorm > 0), cnorm, 1.0)
    umat, sv, vt = np.linalg.svd(nmat / cnorm[:, None], full_matrices=True)
    ok &= sv[:, -1] * COND_MAX_N > sv[:, 0]
    sv = np.where(ok[:, None], sv, 1.0)
    zh = vt[:, 6] / cnorm  # (B, 7)
    q1, q2, h = zh[:, :3], zh[:, 3:6], zh[:, 6]

    # Signed "distances" of zh to the facet hyperplanes of each prism (B, m+2); general position
    # means none is (nearly) zero.
    d1 = h[:, None] * offsets - np.einsum("bk,fk->bf", q1, normals)
    d2 = h[:, None] * offsets - np.einsum("bk,fk->bf", q2, normals)
    size1 = (np.abs(h) + np.abs(q1).sum(axis=1))[:, None]
    size2 = (np.abs(h) + np.abs(q2).sum(axis=1))[:, None]
    ok &= ((np.abs(d1) > D_TOL * size1).all(axis=1)) & ((np.abs(d2) > D_TOL * size2).all(axis=1))
    d1 = np.where(ok[:, None], d1, 1.0)
    d2 = np.where(ok[:, None], d2, 1.0)
    s1, s2 = np.sign(d1), np.sign(d2)

    # e_1F = L psi_1F with psi_1F = (n_F, 0, -o_F) / d_1F and e_2G = L psi_2G with
    # psi_2G = (0, -n_G, o_G) / d_2G (B, m+2, 6), where L = left @ vs (6 x 7) maps any psi in the
    # row space of N to the g with g^T N = psi. Every facet normal solves g^T N = psi for psi the
    # sum of two such terms (which lies in the row space), so it is the matching sum of e's.
    vs = vt[:, :6] / cnorm[:, None, :]  # (B, 6, 7)
    left = umat / sv[:, None, :]  # (B, 6, 6)
    c1 = np.einsum("bkc,fc->bfk", vs[:, :, :3], normals) - vs[:, None, :, 6] * offsets[:, None]
    c2 = vs[:, None, :, 6] * offsets[:, None] - np.einsum("bkc,fc->bfk", vs[:, :, 3:6], normals)
    e1 = np.einsum("bxk,bfk->bfx", left, c1) / d1[..., None]
    e2 = np.einsum("bxk,bfk->bfx", left, c2) / d2[..., None]

    # (2-face, 2-face) facets, kept when sign d_1F == sign d_2G: normal e_1F + e_2G, offset its
    # value at the vertices x_F (piece 1) and x_G (piece 2) of the two faces, averaged.
    x1, x2 = w[:, 0, vertex], w[:, 1, vertex]  # (B, m+2, 6)
    num = (
        np.einsum("bfx,bfx->bf", e1, x1)[:, :, None]
        + np.einsum("bgx,bgx->bg", e2, x2)[:, None, :]
        + np.einsum("bfx,bgx->bfg", e1, x2)
        + np.einsum("bgx,bfx->bfg", e2, x1)
    )
    g = e1[:, :, None, :] + e2[:, None, :, :]  # (B, m+2, m+2, 6)
    gnorm = np.sqrt(np.einsum("bfgx,bfgx->bfg", g, g))
    keep = (s1[:, :, None] == s2[:, None, :]) & (gnorm > 0)  # g = 0: no facet normal
    with np.errstate(divide="ignore", invalid="ignore"):
        dist = np.where(keep, s1[:, :, None] * (0.5 * num) / gnorm, np.inf).min(axis=(1, 2))

    # (silhouette edge, whole other piece) facets, kept when sign d_F != sign d_F' for the two
    # faces F, F' at the edge: normal sign(d_F) e_F + sign(d_F') e_F', constant on the other piece.
    fa, fb = edges[:, 0], edges[:, 1]
    for e, s, other in ((e1, s1, centre[:, 1]), (e2, s2, centre[:, 0])):
        ge = s[:, fa, None] * e[:, fa] + s[:, fb, None] * e[:, fb]  # (B, 3m, 6)
        de = np.einsum("bex,bx->be", ge, other) / np.sqrt(np.einsum("bex,bex->be", ge, ge))
        dist = np.minimum(dist, np.where(s[:, fa] != s[:, fb], de, np.inf).min(axis=1))

    ok &= np.isfinite(dist)
    closure = ok & (dist > FC_TOL * scale)
    eps = np.where(closure, dist, 0.0)
    return eps, closure, ok


def _null_vectors(a: np.ndarray) -> np.ndarray:
    """Unit normals (..., d) of the spans of the d - 1 rows of ``a : (..., d - 1, d)``, and the
    ratio of their smallest to largest singular value (...,)."""
    _, sv, vt = np.linalg.svd(a)
    return vt[..., -1, :], sv[..., -1] / np.maximum(sv[..., 0], 1e-300)


def _parallel_block(w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact epsilon of soft pairs whose normals are opposite (n_2 = -n_1), ``w : (B, 2, 2m, 6)``.

    Both contacts then share their torsion wrench ``tau = (0, s gamma n_1)`` (up to sign), so
    ``piece_i = conv(B_i) + [-tau, tau]`` with ``B_i`` the m-gon of friction-edge wrenches, and
    ``P = Q + [-tau, tau]`` with ``Q = conv(B_1 u B_2)``: a prism over the 5-polytope ``Q``. Its
    facets are the two bases ``Q +/- tau`` (in the 5-flat ``aff(Q)`` moved by ``+/- tau``) and the
    sides ``F + [-tau, tau]`` over the facets F of ``Q``; projected along ``tau`` these are the
    facets of the join of the two (skew) projected m-gons, ``conv(edge of one u the other)``.
    Returns eps, force_closure and ok (B,); grasps not in that structure (not opposite normals,
    unequal torsions, m-gon planes not skew) have ok False. Normals opposite only to within
    ``PARALLEL_TOL`` (``|tau_1 + tau_2| <= PARALLEL_TOL |tau_1|``) are taken with
    ``tau_2 = -tau_1``: that moves every vertex of piece 2, hence the wrench set (in Hausdorff
    distance) and its epsilon, by at most ``PARALLEL_TOL |tau_1|``.
    """
    bsz, _, k, _ = w.shape
    m = k // 2
    finite = np.all(np.isfinite(w), axis=(1, 2, 3))
    w = np.where(finite[:, None, None, None], w, 0.0)
    scale = np.abs(w).max(axis=(1, 2, 3))
    base = 0.5 * (w[:, :, :m] + w[:, :, m:])  # (B, 2, m, 6)
    tors = 0.5 * (w[:, :, :m] - w[:, :, m:])
    tau = tors[:, 0, 0]
    tau_len = np.linalg.norm(tau, axis=1)
    ok = finite & (tau_len > 1e-12 * scale) & (m >= 3)
    ok &= np.abs(tors - tors[:, :, :1]).max(axis=(1, 2, 3)) <= STRUCT_TOL * scale
    ok &= np.linalg.norm(tors[:, 1, 0] + tau, axis=1) <= PARALLEL_TOL * tau_len
    e = tau / np.where(tau_len > 0, tau_len, 1.0)[:, None]
    # Orthonormal basis of the complement of e: rows 1..5 of an SVD of e.
    basis = np.linalg.svd(e[:, None, :], full_matrices=True)[2][:, 1:, :]  # (B, 5, 6)
    spread = np.array([0, m // 3, (2 * m) // 3])
    # Spanning vectors of aff(B_1 u B_2): two in-plane directions of each m-gon and a link.
    b1, b2 = base[:, 0], base[:, 1]
    span = np.stack([b1[:, spread[1]] - b1[:, 0], b1[:, spread[2]] - b1[:, 0],
                     b2[:, spread[1]] - b2[:, 0], b2[:, spread[2]] - b2[:, 0],
                     b2[:, 0] - b1[:, 0]], axis=1)  # (B, 5, 6)
    g, cond6 = _null_vectors(span)
    span5 = np.einsum("bij,bkj->bik", span, basis)  # projected: (B, 5, 5)
    sv5 = np.linalg.svd(span5, compute_uv=False)
    ok &= (cond6 > 1e-9) & (sv5[:, -1] > 1e-9 * np.maximum(sv5[:, 0], 1e-300))
    # Bases Q +/- tau: the origin must lie strictly between them.
    h0 = np.einsum("bj,bj->b", g, b1[:, 0])
    gt = np.abs(np.einsum("bj,bj->b", g, tau))
    ok &= gt > 1e-12 * scale
    dist = gt - np.abs(h0)
    # Sides over the join facets conv(edge j of one m-gon u the other m-gon), in 5-D.
    p1 = np.einsum("bkj,bij->bki", b1, basis)  # (B, m, 5)
    p2 = np.einsum("bkj,bij->bki", b2, basis)
    pts = np.concatenate([p1, p2], axis=1)  # (B, 2m, 5)
    j = np.arange(m)
    d2 = np.stack([p2[:, spread[1]] - p2[:, 0], p2[:, spread[2]] - p2[:, 0]], axis=1)
    d1 = np.stack([p1[:, spread[1]] - p1[:, 0], p1[:, spread[2]] - p1[:, 0]], axis=1)
    rows, anchors, inner = [], [], []
    for own, other_dirs, other in ((p1, d2, p2), (p2, d1, p1)):
        edge = own[:, (j + 1) % m] - own[:, j]  # (B, m, 5)
        link = other[:, :1] - own[:, j]
        rows.append(np.concatenate([edge[:, :, None], np.repeat(other_dirs[:, None], m, 1),
                                    link[:, :, None]], axis=2))  # (B, m, 4, 5)
        anchors.append(own[:, j])
        inner.append(own[:, (j + 2) % m])
    normals, _ = _null_vectors(np.concatenate(rows, axis=1))  # (B, 2m, 5)
    anchor = np.concatenate(anchors, axis=1)
    side = np.einsum("bfi,bfi->bf", normals, np.concatenate(inner, axis=1) - anchor)
    normals = normals * np.where(side > 0, -1.0, 1.0)[..., None]
    offset = np.einsum("bfi,bfi->bf", normals, anchor)
    # Soundness check: every point on the inner side of every side facet.
    excess = np.einsum("bfi,bpi->bfp", normals, pts) - offset[..., None]
    ok &= np.all(excess <= 1e-9 * scale[:, None, None], axis=(1, 2))
    dist = np.minimum(dist, offset.min(axis=1))
    closure = ok & (dist > FC_TOL * scale)
    return np.where(closure, dist, 0.0), closure, ok


def _evaluate_block(w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fast paths on a block ``(B, 2, 2m, 6)``, with the qhull reference where neither applies."""
    eps, closure, fast = _fast_block(w)
    rest = np.flatnonzero(~fast)
    if len(rest):
        e, c, ok = _parallel_block(w[rest])
        eps[rest[ok]], closure[rest[ok]], fast[rest[ok]] = e[ok], c[ok], True
    for i in np.flatnonzero(~fast):
        e, c = epsilon_reference(w[i], power="sum")
        eps[i], closure[i] = e, c
    return eps, closure, fast


def _blocks(n: int) -> list[slice]:
    return [slice(i, min(i + CHUNK, n)) for i in range(0, n, CHUNK)]


def _concat(
    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]], n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if not parts:
        return np.zeros(n), np.zeros(n, bool), np.zeros(n, bool)
    eps, closure, fast = (np.concatenate(x) for x in zip(*parts, strict=True))
    return eps, closure, fast


def epsilon_soft_pair(wrenches: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact Ferrari-Canny epsilon (``power="sum"``) of two-soft-contact grasps.

    wrenches : (B, 2, 2m, 6) from :func:`~dexgen.mechanics.contacts.primitive_wrenches` with the
        soft (prism) model, ``ContactModel(kind="soft", num_cone_faces=m, dexnet=False)``.
    Returns eps (B,) float64, force_closure (B,) bool, fast (B,) bool (False where the grasp fell
    back to the qhull reference :func:`~dexgen.mechanics.hull.epsilon_reference`).
    The batch is processed in blocks of ``CHUNK`` grasps to bound the memory.
    """
    w = _validate(wrenches)
    return _concat([_evaluate_block(w[s]) for s in _blocks(len(w))], len(w))


_WORKER_LIMITS: list[object] = []


def _init_worker() -> None:
    """Pool initializer: one BLAS thread per worker process."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
        return
    _WORKER_LIMITS.append(threadpool_limits(1))


def epsilon_soft_pair_parallel(
    wrenches: np.ndarray, workers: int | None = None, *, start_method: str | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`epsilon_soft_pair` with the blocks spread over a process pool.

    wrenches : (B, 2, 2m, 6). workers : processes, default ``os.cpu_count()``. start_method : the
    multiprocessing start method, default the platform's (``fork`` on Linux up to Python 3.13,
    which starts in milliseconds; ``"spawn"`` costs about a second of interpreter start-up and
    works everywhere: the workers need nothing from the parent but the module itself). Each worker
    limits BLAS to one thread. The blocks are those of the serial call and each is computed by the
    same code, so the results are identical to it. Returns eps (B,), force_closure (B,), fast (B,).
    """
    w = _validate(wrenches)
    blocks = _blocks(len(w))
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if workers <= 1 or len(blocks) <= 1:
        return epsilon_soft_pair(w)
    ctx = mp.get_context(start_method)
    with ctx.Pool(min(workers, len(blocks)), initializer=_init_worker) as pool:
        parts = pool.map(_evaluate_block, [w[s] for s in blocks], chunksize=1)
    return _concat(parts, len(w))
