"""A structured-light depth camera (Primesense / Kinect v1) applied to one rendered depth image.

Unlike :mod:`dexgen.scene.noise` (Dex-Net's training augmentation), this is what one camera does to
one
image. With ``f = fx`` (pixels), ``b`` the camera-projector baseline (metres), ``z`` depth
(metres) and ``theta`` the angle between a pixel's ray and the surface normal (radians):

1. Surface angle, once, from the clean image: the normal of the back-projected surface
   ``p_C = z (x, y, 1)``, ``x = (u - cx) / fx``, ``y = (v - cy) / fy``, from one-sided depth
   differences ``z_u``, ``z_v`` (the side with the smaller jump, so an edge pixel takes its own
   surface's normal). In closed form ``n ~ (-fx z_u, -fy z_v, fx x z_u + fy y z_v + z)``,
   ``n . (x, y, 1) = z``, so ``cos theta = z / (|n| |(x, y, 1)|)``.
2. Invalid pixels (read 0), decided on the clean geometry: (i) the projector shadow, (ii) grazing
   surfaces ``theta > max_angle``, (iv) outside ``[min_range, max_range]`` (again after noise).
   The projector sits at ``(b, 0, 0)`` in the camera frame, rectified with the camera, so a pixel
   ``(v, u)`` is lit from projector column ``u_p = u - f b / z`` of the same row. Another pixel
   ``j`` of the row with the same ``u_p`` is nearer exactly when it lies to the right
   (``u_j > u``: ``f b / z_j - f b / z = u_j - u > 0``), so pixel ``u`` is in shadow iff
   ``u_p(u) > min_{j > u} u_p(j)``: one running minimum from the right per row. Shadows fall on
   the side of a step away from the projector (image left, -x), ``f b (1/z_near - 1/z_far)`` px
   wide.
3. Edge holes, (iii): a discontinuity is a disparity jump over ``edge_disparity_px`` (or a
   valid/invalid boundary) between 4-neighbours; pixels beside one drop with ``edge_dropout``.
4. Lateral noise (Nguyen et al. 2012): ``sigma_L = lateral_a + lateral_b theta / (pi/2 - theta)``
   px, as a nearest-neighbour resampling of the image (holes included) by a random displacement
   ``round(N(0, sigma_L^2))`` in u and v (clipped to ``jitter_radius_px``), for pixels within
   ``jitter_radius_px`` of an edge (the only place where it changes anything).
5. Axial noise (Nguyen, Izadi & Lovell 2012, "Modeling Kinect sensor noise for improved 3D
   reconstruction and tracking", 3DIMPVT; their fit for 10 deg <= theta <= 60 deg, and the extra
   term they give above 60 deg): ``z += sigma_z N(0, 1)`` with
   ``sigma_z(z, theta) = a + b_z (z - z0)^2 [+ c / sqrt(z) theta^2 / (pi/2 - theta)^2 if
   theta > steep_angle]``, a = 0.0012 m, b_z = 0.0019 m^-1, z0 = 0.4 m, c = 0.0001 m^1.5.
6. Disparity quantisation (Khoshelham & Oude Elberink 2012, "Accuracy and resolution of Kinect
   depth data for indoor mapping applications", Sensors 12(2)): ``d = f b / z`` is measured in steps
   of 1 / ``disparity_steps_per_px`` px, ``z_q = f b / (round(d s) / s)``; the depth levels are
   ``~ z^2 / (f b s)`` apart (3.2 mm at 1 m for f = 525 px, b = 0.075 m, s = 8).
7. The range check on the measured depth, then a random dropout of ``dropout`` of the pixels.

Nguyen's sigma_z was measured on a real Kinect, so it already holds its quantisation; adding step
6 makes the total ``~ sqrt(sigma_z^2 + step^2 / 12)`` (2.1 mm instead of 1.9 mm at 1 m).

Timing (``apply_sensor_noise``, default config, a 640 x 480 render of a procedural object, this
project's 2-core VM with another job busy): 27 ms best of 50, 40 ms median; a third of it is the
307,200 normal draws. The render itself takes 7 ms.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import cv2
import numpy as np

from dexgen.common.config import AT_LEAST_ONE, FRACTION, NON_NEGATIVE, POSITIVE, Range
from dexgen.hardware.camera import Intrinsics

log = logging.getLogger(__name__)

_BLOCK_ROWS = 32  # rows of the blocks an image is worked in (32 x 640 float32 = 80 KB)


@dataclass(frozen=True)
class SensorConfig:
    """A Primesense / Kinect v1 structured-light camera. Lengths in metres, angles in radians."""

    #: Camera-projector baseline, m, projector along the camera's +x (Kinect v1: 7.5 cm,
    #: Khoshelham & Oude Elberink 2012).
    baseline: Annotated[float, POSITIVE] = 0.075
    #: Disparity steps per pixel (Kinect v1: 1/8 px, Khoshelham & Oude Elberink 2012; Konolige &
    #: Mihelich, "Technical description of Kinect calibration", ROS wiki); 0 = no quantisation.
    disparity_steps_per_px: Annotated[int, AT_LEAST_ONE] = 8
    #: Axial noise constant term, m (Nguyen, Izadi & Lovell 2012, eq. for 10-60 deg).
    axial_a: Annotated[float, NON_NEGATIVE] = 0.0012
    #: Axial noise quadratic coefficient, m / m^2 (ibid.).
    axial_b: Annotated[float, NON_NEGATIVE] = 0.0019
    #: Depth of the axial noise minimum, m (ibid.).
    axial_z0: Annotated[float, NON_NEGATIVE] = 0.4
    #: Steep-angle axial term coefficient, m^1.5: c / sqrt(z) theta^2 / (pi/2 - theta)^2 (ibid.).
    axial_c: Annotated[float, NON_NEGATIVE] = 0.0001
    #: Angle above which the steep-angle term applies, rad (60 deg, ibid.).
    steep_angle: Annotated[float, Range(ge=0.0, le=math.pi / 2)] = math.radians(60.0)
    #: Lateral noise constant, px (Nguyen et al. 2012: sigma_L = 0.8 + 0.035 theta/(pi/2 - theta)).
    lateral_a: Annotated[float, NON_NEGATIVE] = 0.8
    #: Lateral noise angle coefficient, px (ibid.).
    lateral_b: Annotated[float, NON_NEGATIVE] = 0.035
    #: Lateral jitter applies within this many px of a depth edge (>= 3 sigma_L up to 80 deg).
    jitter_radius_px: Annotated[int, Range(ge=0, le=100)] = 3
    #: Surfaces seen at more than this angle read 0, rad (80 deg; Nguyen et al. could not measure
    #: beyond ~70-80 deg).
    max_angle: Annotated[float, Range(ge=0.0, le=math.pi / 2)] = math.radians(80.0)
    #: A disparity jump over this, px, between 4-neighbours is a depth edge (1 px = 1.1 cm of
    #: depth at 0.65 m; our choice).
    edge_disparity_px: Annotated[float, NON_NEGATIVE] = 1.0
    #: Probability that a pixel beside a depth edge reads 0 (our choice, like Kinect edge holes).
    edge_dropout: Annotated[float, FRACTION] = 0.3
    #: Probability that any pixel reads 0 (our choice).
    dropout: Annotated[float, FRACTION] = 0.002
    #: Nearest valid depth, m (Kinect for Windows v1 near mode: 0.4 m).
    min_range: Annotated[float, NON_NEGATIVE] = 0.4
    #: Farthest valid depth, m (Kinect v1 default mode: 4 m).
    max_range: Annotated[float, POSITIVE] = 4.0
    #: Mark the projector shadow invalid.
    projector_shadow: bool = True

    def __post_init__(self) -> None:
        def check(ok: bool, name: str, want: str) -> None:
            if not ok:
                raise ValueError(f"SensorConfig.{name} must be {want}, got {getattr(self, name)}")

        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            check(isinstance(v, bool) or math.isfinite(v), f.name, "finite")
        for name in ("axial_a", "axial_b", "axial_c", "lateral_a", "lateral_b", "min_range",
                     "edge_disparity_px", "disparity_steps_per_px", "jitter_radius_px"):
            check(getattr(self, name) >= 0, name, ">= 0")
        check(self.baseline > 0, "baseline", "> 0 (m)")
        for name in ("dropout", "edge_dropout"):
            check(0.0 <= getattr(self, name) <= 1.0, name, "in [0, 1]")
        for name in ("steep_angle", "max_angle"):
            check(0.0 < getattr(self, name) < math.pi / 2, name, "in (0, pi/2) rad")
        check(self.max_range > self.min_range, "max_range", f"> min_range ({self.min_range})")


def axial_sigma(z: np.ndarray, theta: np.ndarray, cfg: SensorConfig = SensorConfig()) -> np.ndarray:
    """Axial noise std sigma_z(z, theta) (...) m of depths z (...) m at surface angles theta (...)
    rad (module docstring, step 5); float32 for float32 depths, float64 otherwise."""
    z = np.asarray(z)
    z = z.astype(np.result_type(z.dtype, np.float32), copy=False)
    z, theta = np.broadcast_arrays(z, np.asarray(theta, dtype=z.dtype))
    sigma = np.asarray(cfg.axial_a + cfg.axial_b * (z - cfg.axial_z0) ** 2)
    steep = theta > cfg.steep_angle
    if steep.any():
        t = np.minimum(theta[steep], cfg.max_angle)
        zs = np.maximum(z[steep], 1e-9)
        sigma[steep] += cfg.axial_c / np.sqrt(zs) * t**2 / (np.pi / 2 - t) ** 2
    return sigma


def lateral_sigma_px(theta: np.ndarray, cfg: SensorConfig = SensorConfig()) -> np.ndarray:
    """Lateral noise std sigma_L(theta), px, at surface angles theta (...) rad."""
    theta = np.minimum(np.asarray(theta, dtype=np.float64), cfg.max_angle)
    return cfg.lateral_a + cfg.lateral_b * theta / (np.pi / 2 - theta)


def _along(axis: int, index) -> tuple:
    """The index ``index`` along ``axis`` of an (H, W) array."""
    return (slice(None), index) if axis else (index,)


def _one_sided(z: np.ndarray, axis: int) -> np.ndarray:
    """Derivative (H, W) along ``axis`` (px) of z (H, W) (0 = invalid): of the two neighbour
    differences, the one of smaller magnitude (an invalid neighbour loses by its jump of z)."""
    d = z[_along(axis, slice(1, None))] - z[_along(axis, slice(None, -1))]
    fwd, bwd = d[_along(axis, slice(1, None))], d[_along(axis, slice(None, -1))]
    out = np.empty_like(z)
    out[_along(axis, slice(1, -1))] = np.where(np.abs(bwd) < np.abs(fwd), bwd, fwd)
    out[_along(axis, 0)], out[_along(axis, -1)] = d[_along(axis, 0)], d[_along(axis, -1)]
    return out


def _check_image(depth: np.ndarray) -> np.ndarray:
    z = np.asarray(depth, dtype=np.float32)
    if z.ndim != 2 or min(z.shape) < 2:
        raise ValueError(f"depth must be an (H, W) image with H, W >= 2, got shape {z.shape}")
    return z


def _by_blocks(fn, z: np.ndarray, halo: int) -> np.ndarray:
    """``fn(block, row0)`` on blocks of ``_BLOCK_ROWS`` rows of z (H, W), each with ``halo`` rows
    of context, stitched into (H, W). Small blocks keep the temporaries in cache and below glibc's
    mmap threshold (a fresh mmap costs a page fault per 4 KB on first touch: 2x on this VM)."""
    H = z.shape[0]
    out = None
    for r0 in range(0, H, _BLOCK_ROWS):
        r1 = min(r0 + _BLOCK_ROWS, H)
        a, b = max(r0 - halo, 0), min(r1 + halo, H)
        res = fn(z[a:b], a)
        if out is None:
            out = np.empty(z.shape, dtype=res.dtype)
        out[r0:r1] = res[r0 - a:r1 - a]
    return out


def surface_angle(depth: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Angle (H, W) float32 rad in [0, pi/2] between each pixel's ray and the surface normal
    estimated from the depth image (H, W) m (0 = invalid; there the angle is 0)."""
    z = _check_image(depth)
    x = ((np.arange(z.shape[1]) - intrinsics.cx) / intrinsics.fx).astype(np.float32)[None, :]
    y = ((np.arange(z.shape[0]) - intrinsics.cy) / intrinsics.fy).astype(np.float32)[:, None]

    def rows(zb: np.ndarray, r0: int) -> np.ndarray:
        yb = y[r0:r0 + len(zb)]
        n_x = _one_sided(zb, 1)  # n = (-fx z_u, -fy z_v, n_z); the sign is irrelevant
        n_x *= intrinsics.fx
        n_y = _one_sided(zb, 0)
        n_y *= intrinsics.fy
        n_z = n_x * x
        n_z += n_y * yb
        n_z += zb
        den = np.square(n_x, out=n_x)
        den += np.square(n_y, out=n_y)
        den += np.square(n_z, out=n_z)
        den *= x * x + yb * yb + 1.0
        with np.errstate(divide="ignore", invalid="ignore"):
            cos2 = np.divide(zb * zb, den, out=den)
        cos2[~(zb > 0)] = 1.0
        return np.arccos(np.sqrt(np.minimum(cos2, 1.0, out=cos2), out=cos2), out=cos2)

    return _by_blocks(rows, z, 1)


def projector_shadow(depth: np.ndarray, fx: float, baseline: float) -> np.ndarray:
    """Pixels (H, W) bool of a depth image (H, W) m hidden from a projector ``baseline`` m along
    the camera's +x (rectified, focal ``fx`` px); see the module docstring."""
    u = np.arange(np.shape(depth)[1], dtype=np.float32)[None, :]

    def rows(zb: np.ndarray, r0: int) -> np.ndarray:
        with np.errstate(divide="ignore"):
            u_p = u - np.float32(fx * baseline) / zb  # projector column; -inf where z = 0
        valid = zb > 0
        u_p[~valid] = np.inf
        right_min = np.empty_like(u_p)  # min over j > u of u_p(j)
        right_min[:, -1] = np.inf
        np.minimum.accumulate(u_p[:, :0:-1], axis=1, out=right_min[:, -2::-1])
        right_min += 1e-3
        return valid & (u_p > right_min)

    return _by_blocks(rows, _check_image(depth), 0)


def depth_edges(depth: np.ndarray, fb: float, jump_px: float) -> np.ndarray:
    """Valid pixels (H, W) bool beside a depth edge: a disparity jump ``|fb/z - fb/z'| > jump_px``
    to a 4-neighbour, or a neighbour that is invalid, in the depth image (H, W) m (0 = invalid)."""
    def rows(zb: np.ndarray, r0: int) -> np.ndarray:
        valid = zb > 0
        with np.errstate(divide="ignore"):
            disp = np.where(valid, np.float32(fb) / zb, np.float32(-1e9))  # invalid: a big jump
        edges = np.zeros(zb.shape, dtype=bool)
        for axis in (0, 1):
            step = disp[_along(axis, slice(1, None))] - disp[_along(axis, slice(None, -1))]
            jump = np.abs(step, out=step) > jump_px
            edges[_along(axis, slice(None, -1))] |= jump
            edges[_along(axis, slice(1, None))] |= jump
        return edges & valid

    return _by_blocks(rows, _check_image(depth), 1)


def apply_sensor_noise(depth: np.ndarray, intrinsics: Intrinsics, rng: np.random.Generator,
                       cfg: SensorConfig = SensorConfig()) -> np.ndarray:
    """The image (H, W) float32 m a structured-light camera would return for the clean render
    ``depth`` (H, W) m (0, NaN or inf = no hit); invalid pixels read 0. See the module docstring.

    Draws, in this order: edge dropout (one per edge pixel), lateral displacements (2, pixels
    near edges), axial noise (block by block of rows, float32), the dropped pixels; the same
    ``rng`` state gives the same image.
    """
    z = _check_image(depth)
    H, W = intrinsics.height, intrinsics.width
    if z.shape != (H, W):
        raise ValueError(f"depth must be (H, W) = ({H}, {W}) as the intrinsics, got {z.shape}")
    z = np.where(np.isfinite(z) & (z > 0), z, np.float32(0.0))
    fb = intrinsics.fx * cfg.baseline

    theta = surface_angle(z, intrinsics)
    invalid = projector_shadow(z, intrinsics.fx, cfg.baseline) if cfg.projector_shadow else \
        np.zeros((H, W), dtype=bool)
    invalid |= z < cfg.min_range
    invalid |= z > cfg.max_range
    invalid |= theta > cfg.max_angle
    geom = z
    geom[invalid] = 0.0  # z is our own copy

    edges = depth_edges(geom, fb, cfg.edge_disparity_px)
    at_edge = np.flatnonzero(edges)
    geom.ravel()[at_edge[rng.random(len(at_edge), dtype=np.float32) < cfg.edge_dropout]] = 0.0

    if cfg.lateral_a > 0 or cfg.lateral_b > 0:
        r = cfg.jitter_radius_px
        band = cv2.dilate(edges.view(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8))
        rows, cols = np.nonzero(band)
        step = np.rint(lateral_sigma_px(theta[rows, cols], cfg)
                       * rng.standard_normal((2, len(rows)), dtype=np.float32)).astype(np.intp)
        np.clip(step, -r, r, out=step)
        src_r, src_c = np.clip(rows + step[0], 0, H - 1), np.clip(cols + step[1], 0, W - 1)
        geom[rows, cols], theta[rows, cols] = geom[src_r, src_c], theta[src_r, src_c]

    def measure(g: np.ndarray, r0: int) -> np.ndarray:
        noisy = axial_sigma(g, theta[r0:r0 + len(g)], cfg)
        noisy *= rng.standard_normal(g.shape, dtype=np.float32)
        noisy += g
        if cfg.disparity_steps_per_px > 0:  # z = f b / (round(d s) / s), d = f b / z
            fbs = np.float32(fb * cfg.disparity_steps_per_px)
            with np.errstate(divide="ignore", invalid="ignore"):
                np.divide(fbs, np.rint(np.divide(fbs, noisy, out=noisy), out=noisy), out=noisy)
        keep = g > 0
        keep &= noisy >= cfg.min_range
        keep &= noisy <= cfg.max_range
        noisy[~keep] = 0.0
        return noisy

    out = _by_blocks(measure, geom, 0)
    # Random dropout: Binomial(H W, dropout) pixels, drawn with replacement (~1 repeat per image).
    out.ravel()[rng.integers(0, H * W, rng.binomial(H * W, cfg.dropout))] = 0.0
    return out


def save_sensor_picture(clean: np.ndarray, noisy: np.ndarray, path: str | Path, title: str,
                        crop: tuple[int, int, int, int] | None = None,
                        row: int | None = None) -> None:
    """The clean render (H, W) m, the sensor image (H, W) m with invalid pixels in red, their
    difference, and both depths along image row ``row`` (default: the middle of the crop).
    ``crop`` = (row0, row1, col0, col1), half-open, zooms the pictures (default: all)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r0, r1, c0, c1 = crop or (0, clean.shape[0], 0, clean.shape[1])
    valid_c, valid_n = clean > 0, noisy > 0
    row = (r0 + r1) // 2 if row is None else int(row)
    view = clean[r0:r1, c0:c1][valid_c[r0:r1, c0:c1]]
    lo, hi = (np.percentile(view, [0.5, 99.5]) if len(view) else (0.0, 1.0))
    fig, axes = plt.subplots(2, 2, figsize=(12, 9), constrained_layout=True)
    cmap = matplotlib.colormaps["viridis_r"].with_extremes(bad="red")
    ext = (c0 - 0.5, c1 - 0.5, r1 - 0.5, r0 - 0.5)
    for ax, img, name in ((axes[0, 0], clean, "clean render"), (axes[0, 1], noisy, "sensor")):
        shown = np.where(img > 0, img, np.nan)[r0:r1, c0:c1]
        im = ax.imshow(shown, cmap=cmap, vmin=lo, vmax=hi, extent=ext, interpolation="nearest")
        ax.axhline(row, color="white", lw=0.6, ls=":")
        bad = 100.0 * np.mean(~(img > 0)[r0:r1, c0:c1])
        ax.set_title(f"{name} (red: invalid, {bad:.1f} % of the view)", fontsize=9)
    fig.colorbar(im, ax=axes[0, :], label="depth (m)", shrink=0.8)
    both = valid_c & valid_n
    diff = np.where(both, noisy - clean, np.nan)[r0:r1, c0:c1]
    lim = float(np.nanpercentile(np.abs(diff), 99)) if np.isfinite(diff).any() else 1e-3
    dcmap = matplotlib.colormaps["RdBu_r"].with_extremes(bad=(0.8, 0.8, 0.8))
    im = axes[1, 0].imshow(diff * 1e3, cmap=dcmap, vmin=-lim * 1e3, vmax=lim * 1e3, extent=ext,
                           interpolation="nearest")
    fig.colorbar(im, ax=axes[1, 0], label="sensor - clean (mm)")
    axes[1, 0].set_title("difference (grey: invalid in either)", fontsize=9)
    ax = axes[1, 1]
    cols = np.arange(c0, c1)
    ax.plot(cols, np.where(valid_c[row, c0:c1], clean[row, c0:c1], np.nan), color="k", lw=1,
            label="clean")
    ax.step(cols, np.where(valid_n[row, c0:c1], noisy[row, c0:c1], np.nan), where="mid",
            color="tab:orange", lw=0.8, label="sensor")
    for c in cols[~valid_n[row, c0:c1]]:
        ax.axvspan(c - 0.5, c + 0.5, color="red", alpha=0.25, lw=0)
    ax.invert_yaxis()
    ax.set_xlabel("column (px)")
    ax.set_ylabel("depth (m)")
    ax.set_title(f"row {row} (red: invalid sensor pixels)", fontsize=9)
    ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    """``python -m dexgen.scene.sensor --out sensor.png``: a procedural object, rendered and
    sensed."""
    from dexgen.meshes.intake import load_entry_mesh, read_manifest
    from dexgen.meshes.procedural import generate_meshes
    from dexgen.scene.render import DepthRenderer
    from dexgen.scene.state import StateConfig, sample_state

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--out", default="sensor.png", help="picture to write (PNG)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    rng = np.random.default_rng(args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        generate_meshes(tmp, 1, seed=args.seed)
        entries = read_manifest(tmp)
        state = sample_state(rng, entries, StateConfig())
        mesh = load_entry_mesh(tmp, entries[state.object_index])
    clean, mask = DepthRenderer(mesh).render(state.X_WO, state.X_WC, state.intrinsics)
    noisy = apply_sensor_noise(clean, state.intrinsics, rng)
    rows, cols = np.nonzero(mask)
    m = 40
    crop = (max(rows.min() - m, 0), min(rows.max() + m + 1, clean.shape[0]),
            max(cols.min() - m, 0), min(cols.max() + m + 1, clean.shape[1])) if len(rows) else None
    row = int(np.median(rows)) if len(rows) else None
    save_sensor_picture(clean, noisy, args.out, f"structured-light sensor model: "
                        f"{state.describe()}", crop, row)
    log.info("wrote %s", args.out)


if __name__ == "__main__":
    main()
