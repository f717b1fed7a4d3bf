"""RBF image warping (paper §4.1).

Conventions, for this package and the whole engine:

- **Images** are float arrays of shape (H, W, C) with values in [0, 1]. Conversion to and from
  uint8 happens at the IO edge; `sample_bilinear` also samples uint8 images (in float, unrounded),
  which the renderer uses to move a quarter of the bytes.
- **Points** are (n, 2) arrays of (x, y) pixel coordinates: x is the column, y the row, and the
  centre of pixel ``image[row, col]`` sits at (x, y) = (col, row).

Warps use backward mapping: for every output pixel the RBF says where to sample the source, so the
result has no holes (the paper's forward warp with scanline fill is not needed).

The modules, in the order a reader meets them:

- `_rbf`: the paper: kernels, eq. 3's radii, the fit and its evaluation (`fit_rbf`, `evaluate`,
  `warp_rbf`).
- `_grid`: the coarse grid of §4.1 and its bilinear upsampling.
- `_region`: where the grid is not enough, a `Region` in which the sharp kernels are exact.
- `_options`: `WarpOptions`, the kernel, stride and region of a map as one static value.
- `_programs`: the compiled programs of a map and why there are two: `map_fields` (the solves and
  the small fields) and `maps_from_fields` (the full maps), public for the renderer and `morph`,
  which run the two stages themselves; the sampling program and the field's parts stay inside.
- `_sample`, `_api`: bilinear sampling and the public warps.
"""

from jaxtalk.warp._api import border_anchors as border_anchors
from jaxtalk.warp._api import sampling_map as sampling_map
from jaxtalk.warp._api import warp_batch as warp_batch
from jaxtalk.warp._api import warp_image as warp_image
from jaxtalk.warp._grid import auto_grid as auto_grid
from jaxtalk.warp._grid import grid_shape as grid_shape
from jaxtalk.warp._grid import pixel_coords as pixel_coords
from jaxtalk.warp._grid import resolve_grid as resolve_grid
from jaxtalk.warp._options import WarpOptions as WarpOptions
from jaxtalk.warp._options import options_for as options_for
from jaxtalk.warp._programs import map_fields as map_fields
from jaxtalk.warp._programs import maps_from_fields as maps_from_fields
from jaxtalk.warp._rbf import KERNELS as KERNELS
from jaxtalk.warp._rbf import POLYNOMIALS as POLYNOMIALS
from jaxtalk.warp._rbf import RBF as RBF
from jaxtalk.warp._rbf import Kernel as Kernel
from jaxtalk.warp._rbf import Polynomial as Polynomial
from jaxtalk.warp._rbf import evaluate as evaluate
from jaxtalk.warp._rbf import fit_rbf as fit_rbf
from jaxtalk.warp._rbf import nearest_radii as nearest_radii
from jaxtalk.warp._rbf import warp_rbf as warp_rbf
from jaxtalk.warp._region import SHARP_CELLS as SHARP_CELLS
from jaxtalk.warp._region import Region as Region
from jaxtalk.warp._region import auto_patch as auto_patch
from jaxtalk.warp._region import region_for as region_for
from jaxtalk.warp._sample import coords_for as coords_for
from jaxtalk.warp._sample import sample_bicubic as sample_bicubic
from jaxtalk.warp._sample import sample_bilinear as sample_bilinear
