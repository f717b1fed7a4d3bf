"""Plain NumPy reference implementations, written independently of the JAX engine.

Loops where they make the mathematics obvious; float64 throughout; no normalisation tricks, no
windowing, no shared code with `jaxtalk`. The JAX functions are tested for equality with these.
Points are (x, y) pixel coordinates; images (H, W, C) arrays.
"""

from __future__ import annotations

import math

import numpy as np


def radii(centres):
    """Paper eq. 3: distance from each centre to its nearest other centre."""
    n = len(centres)
    out = np.empty(n)
    for i in range(n):
        best = math.inf
        for j in range(n):
            if i != j:
                best = min(best, float(np.hypot(*(centres[i] - centres[j]))))
        out[i] = best
    return out


def kernel(d, r, name):
    if name == "imq":
        return 1.0 / np.sqrt(d * d + r * r)
    if name == "gaussian":
        return np.exp(-((d / r) ** 2))
    if name == "tps":
        return np.where(d > 0, d * d * np.log(np.where(d > 0, d, 1.0)), 0.0)
    raise ValueError(name)


class RBF:
    """f(x) = p(x) + Σ wᵢ φ(‖x − cᵢ‖; rᵢ), p the identity, an affine map, or nothing."""

    def __init__(self, centres, values, name="imq", r=None, polynomial="identity"):
        c = np.asarray(centres, np.float64)
        v = np.asarray(values, np.float64)
        n, d = c.shape
        self.c, self.name, self.polynomial = c, name, polynomial
        self.r = radii(c) if r is None else np.broadcast_to(np.asarray(r, np.float64), (n,))
        a = np.empty((n, n))
        for i in range(n):
            for j in range(n):
                a[i, j] = kernel(np.linalg.norm(c[i] - c[j]), self.r[j], name)
        if polynomial == "identity":
            sol = np.linalg.solve(a, v - c)
            self.w, self.aff = sol, None
        elif polynomial == "affine":
            p = np.hstack([np.ones((n, 1)), c])
            big = np.zeros((n + d + 1, n + d + 1))
            big[:n, :n], big[:n, n:], big[n:, :n] = a, p, p.T
            rhs = np.vstack([v, np.zeros((d + 1, v.shape[1]))])
            sol = np.linalg.solve(big, rhs)
            self.w, self.aff = sol[:n], sol[n:]
        else:
            self.w, self.aff = np.linalg.solve(a, v), None

    def __call__(self, x):
        x = np.asarray(x, np.float64)
        d = np.sqrt(((x[:, None, :] - self.c[None, :, :]) ** 2).sum(-1))
        out = kernel(d, self.r[None, :], self.name) @ self.w
        if self.polynomial == "identity":
            out = out + x
        elif self.polynomial == "affine":
            out = out + self.aff[0] + x @ self.aff[1:]
        return out


def pixel_grid(height, width):
    ys, xs = np.mgrid[0:height, 0:width]
    return np.stack([xs, ys], -1).astype(np.float64)


def sampling_map(src, dst, anchors, height, width, name="imq", stride=1, patch=None):
    """Backward map (H, W, 2): dense, or on a coarse grid + bilinear upsampling + exact patch."""
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    centres, values = dst, src
    if anchors is not None:
        centres = np.vstack([dst, anchors])
        values = np.vstack([src, anchors])
    f = RBF(centres, values, name, polynomial="affine" if name == "tps" else "identity")
    pix = pixel_grid(height, width)
    if stride == 1:
        return f(pix.reshape(-1, 2)).reshape(height, width, 2)
    gh = math.ceil((height - 1) / stride) + 1
    gw = math.ceil((width - 1) / stride) + 1
    nodes = np.array([[j * stride, i * stride] for i in range(gh) for j in range(gw)], np.float64)
    disp = (f(nodes) - nodes).reshape(gh, gw, 2)
    out = np.empty((height, width, 2))
    for y in range(height):
        i = min(y // stride, gh - 2)
        fy = y / stride - i
        for x in range(width):
            j = min(x // stride, gw - 2)
            fx = x / stride - j
            out[y, x] = (1 - fy) * ((1 - fx) * disp[i, j] + fx * disp[i, j + 1]) + fy * (
                (1 - fx) * disp[i + 1, j] + fx * disp[i + 1, j + 1]
            )
    out += pix
    if patch is not None:
        rows, cols = patch
        cx = 0.5 * (dst[:, 0].min() + dst[:, 0].max())
        cy = 0.5 * (dst[:, 1].min() + dst[:, 1].max())
        c0 = int(np.clip(np.round(cx - cols / 2), 0, width - cols)) // stride * stride
        r0 = int(np.clip(np.round(cy - rows / 2), 0, height - rows)) // stride * stride
        # exact inside the patch: the kernels of the moving points, and of the anchors that lie
        # within three grid cells of another anchor; the rest of the map from the grid as outside
        sharp = list(range(len(dst)))
        if anchors is not None:
            a = np.asarray(anchors, np.float64)
            for i in range(len(a)):
                near = min((np.hypot(*(a[i] - a[j])) for j in range(len(a)) if j != i), default=math.inf)
                if near < 3.0 * stride:
                    sharp.append(len(dst) + i)

        def sharp_sum(x):
            d = np.sqrt(((x[:, None, :] - f.c[None, sharp, :]) ** 2).sum(-1))
            return kernel(d, f.r[None, sharp], name) @ f.w[sharp]

        rest = disp - sharp_sum(nodes).reshape(gh, gw, 2)
        for y in range(r0, r0 + rows):
            i = min(y // stride, gh - 2)
            fy = y / stride - i
            for x in range(c0, c0 + cols):
                j = min(x // stride, gw - 2)
                fx = x / stride - j
                smooth = (1 - fy) * ((1 - fx) * rest[i, j] + fx * rest[i, j + 1]) + fy * (
                    (1 - fx) * rest[i + 1, j] + fx * rest[i + 1, j + 1]
                )
                out[y, x] = pix[y, x] + smooth + sharp_sum(np.array([[x, y]], np.float64))[0]
    return out


def bilinear(image, coords):
    """Sample image at (x, y) coords (H', W', 2) with border clamping; one pixel at a time."""
    image = np.asarray(image, np.float64)
    h, w, ch = image.shape
    out = np.empty((*coords.shape[:-1], ch))
    for idx in np.ndindex(coords.shape[:-1]):
        x = min(max(float(coords[idx][0]), 0.0), w - 1.0)
        y = min(max(float(coords[idx][1]), 0.0), h - 1.0)
        x0, y0 = min(math.floor(x), w - 2), min(math.floor(y), h - 2)
        fx, fy = x - x0, y - y0
        out[idx] = (
            (1 - fy) * (1 - fx) * image[y0, x0]
            + (1 - fy) * fx * image[y0, x0 + 1]
            + fy * (1 - fx) * image[y0 + 1, x0]
            + fy * fx * image[y0 + 1, x0 + 1]
        )
    return out


def keys(d, a=-0.5):
    """Keys' cubic convolution kernel at distance d (IEEE Trans. ASSP 29, 1981, eq. 15)."""
    d = abs(d)
    if d <= 1:
        return (a + 2) * d**3 - (a + 3) * d**2 + 1
    if d < 2:
        return a * d**3 - 5 * a * d**2 + 8 * a * d - 4 * a
    return 0.0


def bicubic(image, coords):
    """Sample image at (x, y) coords with Keys' kernel over the 4 × 4 nearest pixels, indices
    clamped at the border; one pixel at a time."""
    image = np.asarray(image, np.float64)
    h, w, ch = image.shape
    out = np.zeros((*coords.shape[:-1], ch))
    for idx in np.ndindex(coords.shape[:-1]):
        x = min(max(float(coords[idx][0]), 0.0), w - 1.0)
        y = min(max(float(coords[idx][1]), 0.0), h - 1.0)
        x0, y0 = math.floor(x), math.floor(y)
        for j in range(y0 - 1, y0 + 3):
            for i in range(x0 - 1, x0 + 3):
                weight = keys(x - i) * keys(y - j)
                out[idx] += weight * image[min(max(j, 0), h - 1), min(max(i, 0), w - 1)]
    return out


def warp(image, src, dst, anchors=None, name="imq", stride=1, patch=None):
    h, w = image.shape[:2]
    return bilinear(image, sampling_map(src, dst, anchors, h, w, name, stride, patch))


def morph(image0, image1, p0, p1, t, anchors=None, name="imq", stride=1):
    pt = (1 - t) * np.asarray(p0, np.float64) + t * np.asarray(p1, np.float64)
    return (1 - t) * warp(image0, p0, pt, anchors, name, stride) + t * warp(
        image1, p1, pt, anchors, name, stride
    )


def pca(samples, variance=0.99):
    """Eigen-decomposition of the covariance (paper eqs. 4–9), components with max |entry| > 0."""
    x = np.asarray(samples, np.float64).reshape(len(samples), -1)
    mean = x.mean(0)
    cov = (x - mean).T @ (x - mean) / (len(x) - 1)
    vals, vecs = np.linalg.eigh(cov)
    order = np.argsort(vals)[::-1]
    vals, vecs = vals[order], vecs[:, order]
    total = vals.sum()
    k = 0
    acc = 0.0
    while acc < variance * total - 1e-12 * total:
        acc += vals[k]
        k += 1
    comps = vecs[:, :k].T.copy()
    for i in range(k):
        if comps[i, np.argmax(np.abs(comps[i]))] < 0:
            comps[i] *= -1
    return mean, comps, vals[:k], total


def dominance(alpha, theta_ant, theta_car, c, tau):
    """Paper eq. 11, Cohen–Massaro convention: τ = centre − t ≥ 0 uses θ← (anticipation)."""
    theta = theta_ant if tau >= 0 else theta_car
    return alpha * math.exp(-theta * abs(tau) ** c)


def blend(visemes, starts, ends, targets, alpha, theta_ant, theta_car, c, times):
    """Paper eq. 12 as written: ratio of sums over every segment, for every time and PC."""
    n_pcs = targets.shape[1]
    out = np.zeros((len(times), n_pcs))
    for ti, t in enumerate(times):
        for p in range(n_pcs):
            num = den = 0.0
            for v, s, e in zip(visemes, starts, ends, strict=True):
                d = dominance(alpha[v, p], theta_ant[v, p], theta_car[v, p], c[v, p], 0.5 * (s + e) - t)
                num += d * targets[v, p]
                den += d
            out[ti, p] = num / den
    return out


def linear(visemes, starts, ends, targets, times):
    centres = [0.5 * (s + e) for s, e in zip(starts, ends, strict=True)]
    out = np.zeros((len(times), targets.shape[1]))
    for ti, t in enumerate(times):
        if t <= centres[0]:
            out[ti] = targets[visemes[0]]
        elif t >= centres[-1]:
            out[ti] = targets[visemes[-1]]
        else:
            i = max(k for k in range(len(centres)) if centres[k] <= t)
            f = (t - centres[i]) / (centres[i + 1] - centres[i])
            out[ti] = (1 - f) * targets[visemes[i]] + f * targets[visemes[i + 1]]
    return out


def step(visemes, starts, ends, targets, times):
    out = np.zeros((len(times), targets.shape[1]))
    for ti, t in enumerate(times):
        i = 0
        for k, s in enumerate(starts):
            if s <= t:
                i = k
        out[ti] = targets[visemes[i]]
    return out


def context_correction(offsets, table, pcs_matrix, bias, pcs, times, labels, starts, ends, viseme_index):
    """The phone-context correction, frame by frame and offset by offset: the table's row for the
    viseme spoken at each offset (silence outside the phones), plus the blend times the PC matrix,
    plus the bias. `labels`: the phones' viseme labels, `viseme_index`: label → table row."""
    out = np.zeros((len(times), table.shape[2]))
    for ti, t in enumerate(times):
        total = np.array(bias, np.float64)
        for d, offset in enumerate(offsets):
            tau = t + offset
            label = "SIL"
            for lab, s, e in zip(labels, starts, ends, strict=True):
                if s <= tau < e:
                    label = lab
            total = total + table[d, viseme_index[label]]
        for p in range(table.shape[2]):
            for q in range(table.shape[2]):
                total[p] += pcs[ti, q] * pcs_matrix[q, p]
        out[ti] = total
    return out


def units_pull(keys, counts, means, weight, kappa, times, labels, starts, ends, viseme_index, scale=1.0):
    """The triphone units' target and strength, frame by frame: the phone holding each time, its
    neighbours (silence beyond the ends), the matching unit's trajectory interpolated at the time's
    fraction of the phone, and weight · N / (N + kappa); zero strength in silence, outside the
    phones and where no unit matches."""
    n_pos, k = means.shape[1], means.shape[2]
    target = np.zeros((len(times), k))
    strength = np.zeros(len(times))
    for ti, t in enumerate(times):
        held = None
        for m, (s, e) in enumerate(zip(starts, ends, strict=True)):
            if s <= t < e:
                held = m
        if held is None or labels[held] == "SIL":
            continue
        prev = labels[held - 1] if held > 0 else "SIL"
        nxt = labels[held + 1] if held + 1 < len(labels) else "SIL"
        want = (viseme_index[prev], viseme_index[labels[held]], viseme_index[nxt])
        for row in range(len(keys)):
            if tuple(int(v) for v in keys[row]) == want:
                u = (t - starts[held]) / (ends[held] - starts[held])
                grid = [i / (n_pos - 1) for i in range(n_pos)]
                for c in range(k):
                    target[ti, c] = scale * float(np.interp(u, grid, means[row, :, c]))
                strength[ti] = weight * counts[row] / (counts[row] + kappa)
    return target, strength
