"""The PCA shape model of visible articulation (paper §5).

Conventions: a *shape* is the n feature points of one image, an (n, 2) array of (x, y) pixel
coordinates; as a sample vector it is flattened to (2n,) as x₀, y₀, x₁, y₁, … (paper eq. 10).
Both forms are accepted wherever a shape goes in.

`ShapeModel.fit` keeps the principal components that hold the requested fraction of the variance
(99 % in the paper, eqs. 4–9). The sign of each component is fixed so that its entry of largest
magnitude is positive, so refitting the same data gives the same model.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxtalk import _checks


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["mean", "components", "variances", "total_variance"],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class ShapeModel:
    """A truncated PCA model of shapes, a JAX pytree.

    **Fields:**

    - `mean`: (2n,) mean shape μ (eq. 5).
    - `components`: (k, 2n) orthonormal principal components eᵢ, by decreasing variance (eq. 8).
    - `variances`: (k,) their variances λᵢ (covariance normalised by s − 1).
    - `total_variance`: scalar, the total variance of the samples (sum over all eigenvalues).
    """

    mean: jax.Array
    components: jax.Array
    variances: jax.Array
    total_variance: jax.Array

    @property
    def n_components(self) -> int:
        return int(self.components.shape[0])

    @property
    def n_points(self) -> int:
        return int(self.mean.shape[0] // 2)

    @property
    def explained_variance_ratio(self) -> jax.Array:
        """(k,) fraction of the total variance held by each kept component."""
        return self.variances / self.total_variance

    @classmethod
    def fit(
        cls,
        samples: jax.Array,
        *,
        variance: float = 0.99,
        n_components: int | None = None,
    ) -> ShapeModel:
        """Fit the model to shape samples.

        **Arguments:**

        - `samples`: (s, 2n) flattened shapes or (s, n, 2) point sets, s ≥ 2.
        - `variance`: keep the fewest components whose cumulative variance reaches this
          fraction of the total, in (0, 1] (paper: 0.99).
        - `n_components`: keep exactly this many instead (overrides `variance`).

        **Returns:** the fitted `ShapeModel`.
        """
        x = _checks.float_array(samples, "samples")
        if x.ndim == 3 and x.shape[2] == 2:
            x = x.reshape(x.shape[0], -1)
        if x.ndim != 2 or x.shape[1] % 2 or x.shape[0] < 2:
            raise ValueError(
                f"samples: expected shape (s, 2n) or (s, n, 2) with s ≥ 2 samples, got {tuple(x.shape)}"
            )
        _checks.check_finite(x, "samples")
        if not (0.0 < float(variance) <= 1.0):
            raise ValueError(f"variance: expected a fraction in (0, 1], got {variance!r}")
        mean = jnp.mean(x, axis=0)
        centred = x - mean
        # SVD of the centred data: the right singular vectors are the eigenvectors of the
        # covariance (eq. 8), the squared singular values / (s − 1) its eigenvalues.
        _, sing, vt = jnp.linalg.svd(centred, full_matrices=False)
        eig = sing**2 / (x.shape[0] - 1)
        total = jnp.sum(eig)
        if float(total) <= 0.0:
            raise ValueError("samples: all shapes are identical; there is no variance to model")
        rank = int(np.sum(np.asarray(eig) > float(eig[0]) * 1e-12))
        if n_components is not None:
            if not (1 <= n_components <= rank):
                raise ValueError(f"n_components: expected 1 … {rank} (the data's rank), got {n_components}")
            k = int(n_components)
        else:
            cumulative = np.cumsum(np.asarray(eig)) / float(total)
            k = min(int(np.searchsorted(cumulative, float(variance) - 1e-12) + 1), rank)
        comps = vt[:k]
        biggest = jnp.argmax(jnp.abs(comps), axis=1)
        signs = jnp.sign(comps[jnp.arange(k), biggest])
        return cls(mean, comps * signs[:, None], eig[:k], total)

    def project(self, shapes: jax.Array) -> jax.Array:
        """PC coordinates b = (v − μ)·Eᵀ of shapes (…, 2n) or (…, n, 2); returns (…, k)."""
        v = jnp.asarray(shapes, self.mean.dtype)
        if v.shape[-2:] == (self.n_points, 2):
            v = v.reshape(*v.shape[:-2], -1)
        if v.shape[-1] != self.mean.shape[0]:
            raise ValueError(
                f"shapes: expected trailing shape ({self.mean.shape[0]},) or ({self.n_points}, 2), "
                f"got {tuple(v.shape)}"
            )
        return (v - self.mean) @ self.components.T

    def reconstruct(self, coefficients: jax.Array) -> jax.Array:
        """Shapes v = μ + Σ bᵢ eᵢ (eq. 7) from PC coordinates (…, k), as (…, n, 2) points."""
        b = jnp.asarray(coefficients, self.mean.dtype)
        if b.shape[-1:] != (self.n_components,):
            raise ValueError(
                f"coefficients: expected trailing size {self.n_components}, got {tuple(b.shape)}"
            )
        v = self.mean + b @ self.components
        return v.reshape(*v.shape[:-1], self.n_points, 2)
