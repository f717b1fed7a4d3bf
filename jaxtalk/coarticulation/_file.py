"""The coarticulation parameter file (``python -m fitting``'s output, a head's
``coarticulation.npz``): `FittedParams`, its format, and its checked reading."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from jaxtalk.coarticulation._corrections import Articulation, Context, Units
from jaxtalk.coarticulation._dominance import DominanceParams

#: Version of the parameter file format written by `FittedParams.save`.
PARAMS_FORMAT = 1


@dataclasses.dataclass(frozen=True)
class FittedParams:
    """Coarticulation parameters fitted for one head's shape model, as read and written on disk.

    The file (``.npz``, written by ``python -m fitting``, read by ``python -m jaxtalk.render
    --params``) holds the four tables of `DominanceParams` as float64 arrays ``alpha``,
    ``theta_anticipation``, ``theta_carryover``, ``c`` of shape (n_visemes, n_pcs), rows in
    `jaxtalk.phones.VISEMES` order (listed in ``visemes``); optionally ``targets`` (n_visemes, n_pcs),
    the fitted viseme targets in PC coordinates (tracked speech rarely reaches the static targets of
    the viseme images); ``shape_mean`` (2n,) and ``shape_components`` (n_pcs, 2n), the shape model the
    PCs refer to; ``image_size`` (height, width) of the head they were fitted on; ``info``, a JSON
    string (head, tracks, solver, held-out figures); optionally ``articulation_model_mean``,
    ``articulation_real_mean``, ``articulation_gain`` and ``articulation_posture`` (k,), the
    `Articulation` the renderer restores (files without them render without it); optionally
    ``context_offsets`` (W,), ``context_table`` (W, n_visemes, n_pcs), ``context_pcs`` (n_pcs, n_pcs)
    and ``context_bias`` (n_pcs,), the `Context` correction it adds to the blend (files without
    them render the blend alone); optionally ``units_keys`` (K, 3), ``units_counts`` (K,),
    ``units_means`` (K, positions, n_pcs) and ``units_settings`` (weight, kappa), the `Units` the
    blend draws on (files without them render without).

    **Fields:** as in the file; `targets` is None where only the dominance was fitted,
    `articulation` where it was not measured, `context` where no correction was fitted and
    `units` where no units were kept.
    """

    params: DominanceParams
    shape_mean: np.ndarray
    shape_components: np.ndarray
    image_size: tuple[int, int]
    targets: np.ndarray | None = None
    info: dict = dataclasses.field(default_factory=dict)
    articulation: Articulation | None = None
    context: Context | None = None
    units: Units | None = None

    def save(self, path) -> None:
        """Write the file atomically (a temporary file renamed into place)."""
        import json

        from jaxtalk import _io
        from jaxtalk import phones as _phones

        arrays = {name: np.asarray(getattr(self.params, name), np.float64) for name in _PARAM_FIELDS}
        if self.targets is not None:
            arrays["targets"] = np.asarray(self.targets, np.float64)
        if self.articulation is not None:
            for name in _ARTICULATION_FIELDS:
                arrays[f"articulation_{name}"] = np.asarray(getattr(self.articulation, name), np.float64)
            if self.articulation.posture is not None:
                arrays["articulation_posture"] = np.asarray(self.articulation.posture, np.float64)
        if self.context is not None:
            for name in _CONTEXT_FIELDS:
                arrays[f"context_{name}"] = np.asarray(getattr(self.context, name), np.float64)
        if self.units is not None:
            arrays["units_keys"] = np.asarray(self.units.keys, np.int64).reshape(-1, 3)
            arrays["units_counts"] = np.asarray(self.units.counts, np.float64)
            # float32 is ample for PC coordinates in pixels, and halves the largest array of the file
            arrays["units_means"] = np.asarray(self.units.means, np.float32)
            arrays["units_settings"] = np.array([self.units.weight, self.units.kappa], np.float64)
        with _io.atomic_path(path, overwrite=True) as tmp:
            with open(tmp, "wb") as f:
                np.savez(
                    f,
                    format=np.array(PARAMS_FORMAT),
                    visemes=np.array(_phones.VISEMES),
                    shape_mean=np.asarray(self.shape_mean, np.float64),
                    shape_components=np.asarray(self.shape_components, np.float64),
                    image_size=np.asarray(self.image_size, np.int64),
                    info=np.array(json.dumps(self.info)),
                    **arrays,
                )

    @classmethod
    def load(cls, path) -> FittedParams:
        """Read and validate a parameter file; a `ValueError` names the file and what is wrong."""
        import json

        from jaxtalk import _io
        from jaxtalk import phones as _phones

        required = (*_PARAM_FIELDS, "visemes", "shape_mean", "shape_components", "image_size")
        numeric = (*_PARAM_FIELDS, "shape_mean", "shape_components", "image_size", "targets",
                   *(f"articulation_{n}" for n in (*_ARTICULATION_FIELDS, "posture")),
                   *(f"context_{n}" for n in _CONTEXT_FIELDS),
                   *(f"units_{n}" for n in _UNIT_FIELDS))  # fmt: skip
        data = _io.read_npz(path, "coarticulation parameter file", required, numeric=numeric)
        visemes = tuple(str(v) for v in np.atleast_1d(data["visemes"]))
        if visemes != _phones.VISEMES:
            raise ValueError(f"{path}: rows are for visemes {visemes}, expected {_phones.VISEMES}")
        tables = {k: np.asarray(data[k], np.float64) for k in _PARAM_FIELDS}
        comps = np.asarray(data["shape_components"], np.float64)
        mean = np.asarray(data["shape_mean"], np.float64)
        size = np.asarray(data["image_size"], np.float64)
        if (
            comps.ndim != 2
            or mean.shape != (comps.shape[1],)
            or not np.all(np.isfinite(comps) & np.isfinite(mean))
        ):
            raise ValueError(
                f"{path}: shape_components (k, 2n) and shape_mean (2n,) must be finite and agree"
            )
        if size.shape != (2,) or not np.all(np.isfinite(size) & (size >= 1) & (size <= 1e5)):
            raise ValueError(f"{path}: image_size must be [width, height] in pixels, got {size.tolist()}")
        shape = (len(visemes), comps.shape[0])
        for k, v in tables.items():
            if v.shape != shape:
                raise ValueError(f"{path}: {k} has shape {v.shape}, expected {shape} (visemes × PCs)")
            if not np.all(np.isfinite(v) & (v > 0)):
                raise ValueError(f"{path}: {k} has values that are not finite and > 0")
        targets = None
        if "targets" in data:
            targets = np.asarray(data["targets"], np.float64)
            if targets.shape != shape or not np.all(np.isfinite(targets)):
                raise ValueError(f"{path}: targets must be finite, of shape {shape}")
        try:
            info = json.loads(str(data["info"])) if "info" in data else {}
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}: info is not JSON ({err.msg})") from None
        if not isinstance(info, dict):
            raise ValueError(f"{path}: info must be a JSON object")
        articulation = None
        if any(f"articulation_{n}" in data for n in _ARTICULATION_FIELDS):
            try:
                parts = [np.asarray(data[f"articulation_{n}"], np.float64) for n in _ARTICULATION_FIELDS]
            except KeyError as err:
                raise ValueError(f"{path}: incomplete articulation ({err.args[0]} missing)") from None
            if any(a.shape != (shape[1],) or not np.all(np.isfinite(a)) for a in parts) or np.any(
                parts[2] <= 0
            ):
                raise ValueError(
                    f"{path}: articulation must be finite arrays of shape ({shape[1]},), gains > 0"
                )
            posture = None
            if "articulation_posture" in data:
                posture = np.asarray(data["articulation_posture"], np.float64)
                if posture.shape != (shape[1],) or not np.all(np.isfinite(posture)):
                    raise ValueError(f"{path}: articulation_posture must be finite, of shape ({shape[1]},)")
            articulation = Articulation(*parts, posture)
        context = None
        if any(f"context_{n}" in data for n in _CONTEXT_FIELDS):
            context = _load_context(path, data, shape)
        units = None
        if any(f"units_{n}" in data for n in _UNIT_FIELDS):
            units = _load_units(path, data, shape)
        return cls(
            DominanceParams(*(jnp.asarray(tables[k]) for k in _PARAM_FIELDS)),
            mean,
            comps,
            tuple(int(v) for v in size),
            targets,
            info,
            articulation,
            context,
            units,
        )

    def for_shape_model(
        self, model, image_size, *, where="params"
    ) -> tuple[DominanceParams, np.ndarray | None]:
        """The parameters and targets for a head whose shape model is `model` at `image_size`.

        The PCs of a head scaled by s are those of the original head times s (the components are
        the same directions), so targets are rescaled; a head with another shape model is refused,
        since its PCs mean other movements.
        """
        comps = np.asarray(model.components, np.float64)
        if comps.shape != self.shape_components.shape or not np.allclose(
            np.abs(np.sum(comps * self.shape_components, axis=1)), 1.0, atol=1e-3
        ):
            raise ValueError(
                f"{where}: fitted for another shape model ({self.shape_components.shape[0]} PCs of the head "
                f"{self.info.get('head', '?')!r}); this head has {comps.shape[0]} PCs with other directions"
            )
        targets = None
        if self.targets is not None:
            targets = self.targets * (float(image_size[0]) / float(self.image_size[0]))
        return self.params, targets


_PARAM_FIELDS = ("alpha", "theta_anticipation", "theta_carryover", "c")
_ARTICULATION_FIELDS = ("model_mean", "real_mean", "gain")
_CONTEXT_FIELDS = ("offsets", "table", "pcs", "bias")
_UNIT_FIELDS = ("keys", "counts", "means", "settings")


def _load_units(path, data, shape: tuple[int, int]) -> Units:
    """The `Units` of a parameter file's ``units_*`` arrays, checked against its (n_visemes,
    n_pcs) `shape`; a `ValueError` names the file and the array."""
    try:
        parts = {n: np.asarray(data[f"units_{n}"], np.float64) for n in _UNIT_FIELDS}
    except KeyError as err:
        raise ValueError(f"{path}: incomplete units ({err.args[0]} missing)") from None
    n_vis, k = shape
    keys, counts, means, settings = (parts[n] for n in _UNIT_FIELDS)
    n = keys.shape[0] if keys.ndim == 2 else -1
    if n < 0 or keys.shape != (n, 3) or not np.all((keys == np.round(keys)) & (keys >= 0) & (keys < n_vis)):
        raise ValueError(
            f"{path}: units_keys must be (K, 3) viseme rows in 0…{n_vis - 1}, got shape {keys.shape}"
        )
    if counts.shape != (n,) or not np.all(np.isfinite(counts) & (counts >= 1)):
        raise ValueError(f"{path}: units_counts must be ({n},) occurrences, each at least 1")
    if means.ndim != 3 or means.shape[0] != n or means.shape[1] < 1 or means.shape[2] != k:
        raise ValueError(f"{path}: units_means must be of shape ({n}, positions, {k}), got {means.shape}")
    if not np.all(np.isfinite(means)):
        raise ValueError(f"{path}: units_means must be finite")
    if settings.shape != (2,) or not (0.0 <= settings[0] <= 1.0 and 0.0 <= settings[1] < np.inf):
        got = settings.tolist()
        raise ValueError(f"{path}: units_settings must be [weight in 0…1, kappa ≥ 0], got {got}")
    return Units(keys.astype(np.int64), counts, means, float(settings[0]), float(settings[1]))


def _load_context(path, data, shape: tuple[int, int]) -> Context:
    """The `Context` of a parameter file's ``context_*`` arrays, checked against its
    (n_visemes, n_pcs) `shape`; a `ValueError` names the file and the array."""
    try:
        parts = {n: np.asarray(data[f"context_{n}"], np.float64) for n in _CONTEXT_FIELDS}
    except KeyError as err:
        raise ValueError(f"{path}: incomplete context correction ({err.args[0]} missing)") from None
    n_vis, k = shape
    width = parts["offsets"].shape[0] if parts["offsets"].ndim == 1 else -1
    expected = {"offsets": (width,), "table": (width, n_vis, k), "pcs": (k, k), "bias": (k,)}
    for name, a in parts.items():
        if width < 1 or a.shape != expected[name] or not np.all(np.isfinite(a)):
            raise ValueError(
                f"{path}: context_{name} must be finite, of shape {expected[name]} "
                f"(W offsets × visemes × PCs), got {a.shape}"
            )
    if np.any(np.abs(parts["offsets"]) > 5.0):
        got = parts["offsets"].tolist()
        raise ValueError(f"{path}: context_offsets must be seconds within ±5, got {got}")
    return Context(**parts)
