"""Warp speed against the peers, and coarse-grid accuracy, in one run: ``python benchmarks/warp.py``.

For each image size, one warp of a face-like configuration (22 lip and chin points of
`jaxtalk.synthetic` plus 28 anchors, closed → open mouth) with:

- jaxtalk dense (grid=1), jaxtalk default (grid 8 + exact patch around the lips), the paper's
  plain coarse grid (grid 8, patch=None), and the renderer's static window (exact only for the
  sharp kernels, in a region fixed in advance: `warp.region_for`);
- NumPy, vectorised (dense IMQ evaluation + fancy-index bilinear sampling);
- scipy ``RBFInterpolator`` (IMQ, identity term, paper radii not available: ε = 1/mean radius) +
  ``scipy.ndimage.map_coordinates``;
- scikit-image ``ThinPlateSplineTransform`` + ``skimage.transform.warp``;
- OpenCV ``remap`` with a precomputed map (resampling alone: the floor), where OpenCV is installed.

Then vmapped batches of 32 warps at 256², and the maximum map error of grid 4/8/16 with and
without the patch against the dense map. Times are medians over repeats, float32, after warm-up.
Prints tables; asserts nothing.
"""

from __future__ import annotations

import argparse
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxtalk import synthetic, warp


def timed(fn, *, repeats: int, min_time: float = 0.3) -> float:
    """Median wall time in ms of `fn()` (which must block until its result is ready)."""
    fn()
    samples = []
    start = time.perf_counter()
    while len(samples) < repeats or (time.perf_counter() - start < min_time and len(samples) < 200):
        t0 = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(samples)


def case(size: int):
    p0 = synthetic.face_points(size, opening=0.0).astype(np.float32)
    p1 = synthetic.face_points(size, opening=1.0, spread=-0.3).astype(np.float32)
    anchors = synthetic.face_anchors(size).astype(np.float32)
    image = synthetic.draw_face(p0, size)
    return image, p0, p1, anchors


def numpy_warp(image, src, dst, anchors):
    """Dense IMQ backward warp in vectorised NumPy (float32), paper radii, identity term."""
    c = np.vstack([dst, anchors]).astype(np.float64)
    v = np.vstack([src, anchors]).astype(np.float64)
    d2 = ((c[:, None] - c[None]) ** 2).sum(-1)
    np.fill_diagonal(d2, np.inf)
    r = np.sqrt(d2.min(1))
    np.fill_diagonal(d2, 0.0)
    w = np.linalg.solve(1.0 / np.sqrt(d2 + r[None] ** 2), v - c).astype(np.float32)
    h, wd = image.shape[:2]
    ys, xs = np.mgrid[0:h, 0:wd].astype(np.float32)
    cf, rf = c.astype(np.float32), r.astype(np.float32)
    mx, my = xs.copy(), ys.copy()
    for i in range(len(cf)):  # one centre at a time keeps memory at the image's size
        phi = 1.0 / np.sqrt((xs - cf[i, 0]) ** 2 + (ys - cf[i, 1]) ** 2 + rf[i] ** 2)
        mx += w[i, 0] * phi
        my += w[i, 1] * phi
    x = np.clip(mx, 0, wd - 1)
    y = np.clip(my, 0, h - 1)
    x0 = np.minimum(np.floor(x), wd - 2).astype(np.intp)
    y0 = np.minimum(np.floor(y), h - 2).astype(np.intp)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    top = image[y0, x0] * (1 - fx) + image[y0, x0 + 1] * fx
    bottom = image[y0 + 1, x0] * (1 - fx) + image[y0 + 1, x0 + 1] * fx
    return top * (1 - fy) + bottom * fy


def speed_table(sizes, repeats):
    return [speed_row(size, repeats) for size in sizes]


def speed_row(size, repeats):
    from scipy.interpolate import RBFInterpolator
    from scipy.ndimage import map_coordinates
    from skimage.transform import ThinPlateSplineTransform
    from skimage.transform import warp as sk_warp

    try:
        import cv2
    except ImportError:  # OpenCV is optional: the floor row is skipped without it
        cv2 = None
    image, src, dst, anchors = case(size)
    img_j = jnp.asarray(image)
    centres = np.vstack([dst, anchors]).astype(np.float64)
    values = np.vstack([src, anchors]).astype(np.float64)
    eps = 1.0 / float(np.mean(np.asarray(warp.nearest_radii(jnp.asarray(centres)))))
    ys, xs = np.mgrid[0:size, 0:size]
    pix = np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float64)

    def scipy_warp():
        f = RBFInterpolator(centres, values - centres, kernel="inverse_multiquadric", epsilon=eps, degree=-1)
        m = pix + f(pix)
        coords = np.stack([m[:, 1].reshape(size, size), m[:, 0].reshape(size, size)])
        return np.stack(
            [map_coordinates(image[..., ch], coords, order=1, mode="nearest") for ch in range(3)], -1
        )

    def skimage_warp():
        # skimage's warp wants the inverse map (output → input coords), so estimate dst → src
        tps = ThinPlateSplineTransform.from_estimate(centres, values)
        return sk_warp(image, tps, order=1, mode="edge")

    def jax_fn(**kw):
        return lambda: warp.warp_image(img_j, src, dst, anchors=anchors, **kw).block_until_ready()

    # the renderer's way: a region fixed in advance around the sharp kernels, solve + fields and
    # maps + sampling as two programs (`warp.region_for`, `warp.map_fields`, `warp.maps_from_fields`)
    stride = warp.auto_grid(size, size)
    region = warp.region_for((size, size), stride, dst[None], anchors=anchors)
    options = warp.WarpOptions("imq", stride, region)
    src_j, dst_j, anc_j = (jnp.asarray(x, jnp.float32) for x in (src, dst, anchors))

    @jax.jit
    def fields(s, d, a):
        return warp.map_fields(s, d, a, None, shape=(size, size), options=options)

    @jax.jit
    def draw(img, f):
        (coords,) = warp.maps_from_fields(f, shape=(size, size), options=options)
        return warp.sample_bilinear(img, coords)

    slow = max(1, repeats // 5)
    row = {
        "size": size,
        "jaxtalk dense": timed(jax_fn(grid=1), repeats=repeats),
        "jaxtalk default": timed(jax_fn(), repeats=repeats),
        "jaxtalk plain grid 8": timed(jax_fn(grid=8, patch=None), repeats=repeats),
        "jaxtalk static window": timed(
            lambda: draw(img_j, fields(src_j, dst_j, anc_j)).block_until_ready(), repeats=repeats
        ),
        "NumPy dense": timed(lambda: numpy_warp(image, src, dst, anchors), repeats=slow),
        "scipy RBF + map_coordinates": timed(scipy_warp, repeats=slow),
        "skimage TPS + warp": timed(skimage_warp, repeats=slow),
    }
    if cv2 is not None:
        m = np.asarray(warp.sampling_map((size, size), src, dst, anchors=anchors))
        mx, my = np.ascontiguousarray(m[..., 0]), np.ascontiguousarray(m[..., 1])
        row["OpenCV remap (floor)"] = timed(
            lambda mx=mx, my=my, image=image: cv2.remap(
                image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
            ),
            repeats=repeats,
        )
    return row


def print_speed(rows):
    names = [k for k in rows[0] if k != "size"]
    print("\nms per warp (22 points + 28 anchors, float32; ratio = that row's time / jaxtalk default)")
    header = f"| {'method':30s} |" + "".join(f" {r['size']}² ms | ratio |" for r in rows)
    print(header)
    print("|" + "-" * 32 + "|" + "---------:|------:|" * len(rows))
    for name in names:
        cells = "".join(
            f" {r[name]:8.2f} | {r[name] / r['jaxtalk default']:5.1f} |"
            if name in r
            else "        – |     – |"
            for r in rows
        )
        print(f"| {name:30s} |{cells}")


def batch_throughput(size=256, batch=32, repeats=30):
    _, src, _, anchors = case(size)
    opens = np.linspace(0.0, 1.0, batch)
    dst = np.stack([synthetic.face_points(size, opening=o) for o in opens]).astype(np.float32)
    images = jnp.asarray(np.stack([synthetic.draw_face(d, size) for d in dst[:1]] * batch))
    out = {}
    for label, patch in (("default", "auto"), ("plain grid 8", None)):
        ms = timed(
            lambda patch=patch: warp.warp_batch(
                images, src, dst, anchors=anchors, patch=patch
            ).block_until_ready(),
            repeats=repeats,
        )
        out[label] = batch / (ms / 1e3)
    print(
        f"\nvmapped batches of {batch} warps at {size}²: "
        + ", ".join(f"{k} {v:,.0f} warps/s" for k, v in out.items())
    )
    return out


def accuracy_table(sizes):
    print(
        "\nmax |coarse map − dense map| in px, worst of 4 face configurations (closed ↔ open, spread ↔ round)"
    )
    print("| size | grid 4 | grid 8 | grid 16 | grid 4 plain | grid 8 plain | grid 16 plain |")
    print("|-----:|-------:|-------:|--------:|-------------:|-------------:|--------------:|")
    cases = [(0.0, 1.0, 0.0), (1.0, 0.0, -0.5), (0.3, 1.0, 0.5), (0.5, 0.2, -1.0)]
    for size in sizes:
        anchors = synthetic.face_anchors(size)
        errs = {}
        for o0, o1, spread in cases:
            p0 = synthetic.face_points(size, opening=o0)
            p1 = synthetic.face_points(size, opening=o1, spread=spread)
            dense = np.asarray(warp.sampling_map((size, size), p0, p1, anchors=anchors, grid=1))
            for g in (4, 8, 16):
                for patch in ("auto", None):
                    m = np.asarray(
                        warp.sampling_map((size, size), p0, p1, anchors=anchors, grid=g, patch=patch)
                    )
                    key = (g, patch)
                    errs[key] = max(errs.get(key, 0.0), float(np.abs(m - dense).max()))
        cells = " | ".join(f"{errs[(g, 'auto')]:.2f}" for g in (4, 8, 16))
        plain = " | ".join(f"{errs[(g, None)]:.2f}" for g in (4, 8, 16))
        print(f"| {size} | {cells} | {plain} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[256, 512, 1024])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--quick", action="store_true", help="small sizes and few repeats (smoke run)")
    args = parser.parse_args()
    if args.quick:
        args.sizes, args.repeats = [128], 3
    print(f"jax {jax.__version__} on {jax.devices()[0].platform}, {jax.device_count()} device(s)")
    print_speed(speed_table(args.sizes, args.repeats))
    batch_throughput(repeats=args.repeats + 10)  # each batch is ~20 ms: cheap to repeat, and noisy
    accuracy_table(args.sizes)


if __name__ == "__main__":
    main()
