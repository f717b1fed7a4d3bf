"""`WarpOptions`: how a warp's map is evaluated, resolved once and passed as one static value."""

from __future__ import annotations

import dataclasses

from jaxtalk import _checks
from jaxtalk.warp._grid import resolve_grid
from jaxtalk.warp._rbf import KERNELS
from jaxtalk.warp._region import Region, placed_region


@dataclasses.dataclass(frozen=True)
class WarpOptions:
    """How the backward map of a warp is evaluated: frozen and hashable, a compile-time argument
    of the programs that make maps.

    **Fields:**

    - `kernel`: ``"imq"`` (default), ``"gaussian"`` or ``"tps"``.
    - `stride`: the coarse-grid stride in pixels (1: every pixel exactly).
    - `region`: where sharp kernels are evaluated exactly (`Region`), or None for the paper's
      plain coarse grid.

    Radii are not options but data (an array per call); None means paper eq. 3.
    """

    kernel: str = "imq"
    stride: int = 1
    region: Region | None = None

    def __post_init__(self) -> None:
        _checks.choice(self.kernel, "kernel", KERNELS)
        if isinstance(self.stride, bool) or not isinstance(self.stride, int) or self.stride < 1:
            raise ValueError(f"stride: expected a positive integer, got {self.stride!r}")

    @classmethod
    def resolve(
        cls, shape: tuple[int, int], *, kernel: str = "imq", grid="auto", patch="auto", focus=None,
        anchors=None,
    ) -> WarpOptions:  # fmt: skip
        """The options that `warp_image`'s `kernel`, `grid` and `patch` arguments mean for an
        image of `shape` whose moving points are `focus` (n, 2) (or (B, n, 2): one region size for
        the whole batch, large enough for every member's bounding box)."""
        height, width = shape
        kernel = _checks.choice(kernel, "kernel", KERNELS)
        stride = resolve_grid(grid, height, width)
        return cls(kernel, stride, placed_region(patch, height, width, stride, focus, anchors))


def options_for(options, shape: tuple[int, int], *, kernel="imq", grid="auto", patch="auto", focus=None,
                anchors=None) -> WarpOptions:  # fmt: skip
    """The options of a public warp: `options` as given, or those its `kernel`, `grid` and `patch`
    keywords mean (`WarpOptions.resolve`); a `ValueError` when both are given."""
    if options is None:
        return WarpOptions.resolve(shape, kernel=kernel, grid=grid, patch=patch, focus=focus, anchors=anchors)
    if not isinstance(options, WarpOptions):
        raise ValueError(f"options: expected a WarpOptions, got {type(options).__name__}")
    if (kernel, grid, patch) != ("imq", "auto", "auto"):
        raise ValueError("options: give a WarpOptions or the kernel, grid and patch keywords, not both")
    return options
