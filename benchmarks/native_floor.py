"""Is XLA's bilinear gather the floor of the warp? ``python benchmarks/native_floor.py``.

Samples one image at one sampling map (the default warp's, 22 points + 28 anchors) four ways, in
one run, per image size:

- ``warp.sample_bilinear`` under `jax.jit` (XLA's gather: what every jaxtalk warp uses);
- the same arithmetic as a plain C++ loop, compiled here with the system's ``g++``
  (``-O3 -march=native -ffast-math``) and called inside `jax.jit` through `jax.ffi`, on one and on
  two threads; and a loop for 3 channels written so that g++ vectorises it (gathers), likewise;
- OpenCV ``remap`` with the same map (float32, bilinear, border replicated), where installed.

It needs a C++ compiler and jaxlib's FFI headers (``jax.ffi.include_dir()``) and skips the C++
rows without them. The loop is not a jaxtalk code path: it only measures how much a hand-written
kernel outside XLA would buy. Prints a table and the largest difference from XLA's result;
asserts nothing.
"""

from __future__ import annotations

import argparse
import ctypes
import functools
import shutil
import subprocess
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import warp as warp_benchmark  # benchmarks/warp.py, beside this script: its face case and timing

from jaxtalk import warp

SOURCE = r"""
#include <cmath>
#include <cstdint>
#include <thread>
#include <vector>
#include "xla/ffi/api/ffi.h"
namespace ffi = xla::ffi;

// rows [r0, r1) of the output: the arithmetic of jaxtalk.warp.sample_bilinear, pixel by pixel
static void rows(const float* img, const float* xy, float* out, int64_t h, int64_t w, int64_t c,
                 int64_t ow, int64_t r0, int64_t r1) {
  const float xmax = float(w - 1), ymax = float(h - 1);
  for (int64_t r = r0; r < r1; ++r) {
    for (int64_t j = 0; j < ow; ++j) {
      const float* p = xy + (r * ow + j) * 2;
      float x = std::fmin(std::fmax(p[0], 0.f), xmax);
      float y = std::fmin(std::fmax(p[1], 0.f), ymax);
      float x0 = std::fmin(std::floor(x), float(w - 2));
      float y0 = std::fmin(std::floor(y), float(h - 2));
      float fx = x - x0, fy = y - y0;
      const float* a = img + (int64_t(y0) * w + int64_t(x0)) * c;
      const float* b = a + w * c;
      float* o = out + (r * ow + j) * c;
      for (int64_t k = 0; k < c; ++k) {
        float top = a[k] * (1 - fx) + a[k + c] * fx;
        float bottom = b[k] * (1 - fx) + b[k + c] * fx;
        o[k] = top * (1 - fy) + bottom * fy;
      }
    }
  }
}

// the same for C = 3 in lerp form (a + (b − a)·f, one rounding apart), which g++ vectorises with
// gathers (AVX2 / AVX-512); the loop above it does not
static void rows3(const float* __restrict img, const float* __restrict xy, float* __restrict out,
                  int64_t h, int64_t w, int64_t /* c = 3 */, int64_t ow, int64_t r0, int64_t r1) {
  const float xmax = float(w - 1), ymax = float(h - 1), xm2 = float(w - 2), ym2 = float(h - 2);
  const int iw = int(w);
  for (int64_t r = r0; r < r1; ++r) {
    const float* p = xy + r * ow * 2;
    float* o = out + r * ow * 3;
    for (int j = 0; j < int(ow); ++j) {
      float x = std::fmin(std::fmax(p[2 * j], 0.f), xmax);
      float y = std::fmin(std::fmax(p[2 * j + 1], 0.f), ymax);
      float x0 = std::fmin(std::floor(x), xm2), y0 = std::fmin(std::floor(y), ym2);
      float fx = x - x0, fy = y - y0;
      int i = (int(y0) * iw + int(x0)) * 3, k = i + iw * 3;
      float t0 = img[i] + (img[i + 3] - img[i]) * fx;
      float t1 = img[i + 1] + (img[i + 4] - img[i + 1]) * fx;
      float t2 = img[i + 2] + (img[i + 5] - img[i + 2]) * fx;
      float b0 = img[k] + (img[k + 3] - img[k]) * fx;
      float b1 = img[k + 1] + (img[k + 4] - img[k + 1]) * fx;
      float b2 = img[k + 2] + (img[k + 5] - img[k + 2]) * fx;
      o[3 * j] = t0 + (b0 - t0) * fy;
      o[3 * j + 1] = t1 + (b1 - t1) * fy;
      o[3 * j + 2] = t2 + (b2 - t2) * fy;
    }
  }
}

// (image, coords, out, h, w, c, out width, first row, end row)
using Rows = void (*)(const float*, const float*, float*, int64_t, int64_t, int64_t, int64_t,
                     int64_t, int64_t);

// the output rows split evenly over `threads` threads (this one included)
static void split(Rows rows, ffi::Buffer<ffi::F32>& image, ffi::Buffer<ffi::F32>& coords,
                  ffi::ResultBuffer<ffi::F32>& out, int64_t threads) {
  auto d = image.dimensions();
  int64_t oh = coords.dimensions()[0], ow = coords.dimensions()[1];
  std::vector<std::thread> pool;
  for (int64_t t = 0; t < threads; ++t) {
    auto part = [=, &image, &coords, &out] {
      rows(image.typed_data(), coords.typed_data(), out->typed_data(), d[0], d[1], d[2], ow,
           oh * t / threads, oh * (t + 1) / threads);
    };
    if (t + 1 < threads) pool.emplace_back(part); else part();
  }
  for (auto& t : pool) t.join();
}

static ffi::Error SampleImpl(ffi::Buffer<ffi::F32> image, ffi::Buffer<ffi::F32> coords,
                             ffi::ResultBuffer<ffi::F32> out, int64_t threads) {
  split(rows, image, coords, out, threads);
  return ffi::Error::Success();
}

static ffi::Error Sample3Impl(ffi::Buffer<ffi::F32> image, ffi::Buffer<ffi::F32> coords,
                              ffi::ResultBuffer<ffi::F32> out, int64_t threads) {
  if (image.dimensions()[2] != 3) return ffi::Error::InvalidArgument("Sample3 takes 3 channels");
  split(rows3, image, coords, out, threads);
  return ffi::Error::Success();
}

#define BIND ffi::Ffi::Bind()                    \
                 .Arg<ffi::Buffer<ffi::F32>>()   \
                 .Arg<ffi::Buffer<ffi::F32>>()   \
                 .Ret<ffi::Buffer<ffi::F32>>()   \
                 .Attr<int64_t>("threads")
XLA_FFI_DEFINE_HANDLER_SYMBOL(Sample, SampleImpl, BIND);
XLA_FFI_DEFINE_HANDLER_SYMBOL(Sample3, Sample3Impl, BIND);
"""


def build(folder: Path):
    """Compile the loop and register it with XLA; None (and why) where that cannot be done."""
    compiler = shutil.which("g++") or shutil.which("c++")
    if compiler is None:
        return None, "no C++ compiler on PATH"
    src, lib = folder / "sample.cc", folder / "libsample.so"
    src.write_text(SOURCE)
    command = [compiler, "-O3", "-march=native", "-ffast-math", "-std=c++17", "-shared", "-fPIC", "-w",
               f"-I{jax.ffi.include_dir()}", str(src), "-o", str(lib), "-lpthread"]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        lines = done.stderr.splitlines()
        errors = [line for line in lines if "error" in line] or lines[-1:] or [f"exit {done.returncode}"]
        return None, f"compilation failed: {errors[0].strip()}"
    handle = ctypes.cdll.LoadLibrary(str(lib))
    jax.ffi.register_ffi_target("jaxtalk_bench_sample", jax.ffi.pycapsule(handle.Sample), platform="cpu")
    jax.ffi.register_ffi_target("jaxtalk_bench_sample3", jax.ffi.pycapsule(handle.Sample3), platform="cpu")

    def sample(image, coords, threads: int, target: str):
        shape = jax.ShapeDtypeStruct((*coords.shape[:2], image.shape[2]), jnp.float32)
        return jax.ffi.ffi_call(target, shape)(image, coords, threads=np.int64(threads))

    return jax.jit(sample, static_argnums=(2, 3)), ""


def row(size: int, native, cv2, repeats: int) -> str:
    """One table row: the four samplings of one image at one map."""
    image, p0, p1, anchors = warp_benchmark.case(size)
    image = jnp.asarray(image)
    coords = jax.block_until_ready(warp.sampling_map((size, size), p0, p1, anchors=anchors))
    xla = jax.jit(warp.sample_bilinear)
    base = warp_benchmark.timed(lambda: xla(image, coords).block_until_ready(), repeats=repeats)
    cells, diff = [f"{base:8.2f}"], "–"
    if native is not None:
        diffs = []
        for target in ("jaxtalk_bench_sample", "jaxtalk_bench_sample3"):
            for threads in (1, 2):
                run = functools.partial(native, image, coords, threads, target)
                ms = warp_benchmark.timed(lambda run=run: run().block_until_ready(), repeats=repeats)
                cells.append(f"{ms:8.2f} ({ms / base:4.2f}×)")
            diffs.append(float(jnp.abs(native(image, coords, 2, target) - xla(image, coords)).max()))
        diff = " / ".join(f"{d:.1e}" for d in diffs)
    else:
        cells += ["–"] * 4
    if cv2 is not None:
        img, m = np.asarray(image), np.asarray(coords)
        mx, my = np.ascontiguousarray(m[..., 0]), np.ascontiguousarray(m[..., 1])
        remap = functools.partial(cv2.remap, img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        ms = warp_benchmark.timed(remap, repeats=repeats)
        cells.append(f"{ms:8.2f} ({ms / base:4.2f}×)")
    else:
        cells.append("–")
    return f"| {size} | " + " | ".join(cells) + f" | {diff} |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[256, 512, 1024])
    parser.add_argument("--repeats", type=int, default=100)
    args = parser.parse_args()
    try:
        import cv2
    except ImportError:
        cv2 = None
    with tempfile.TemporaryDirectory() as tmp:
        native, why = build(Path(tmp))
        print(f"jax {jax.__version__}; C++ loop: {'g++ -O3 -march=native -ffast-math' if native else why}")
        print("\nms per sampling of a float32 RGB image at a precomputed map (ratio = time / XLA)")
        print(
            "| size | XLA gather | C++, 1 thread | C++, 2 threads | C++ vectorised, 1 | C++ vectorised, 2 "
            "| OpenCV remap | max abs(C++ − XLA), plain / vectorised |"
        )
        print("|-----:|" + "------:|" * 6 + "------:|")
        for size in args.sizes:
            print(row(size, native, cv2, args.repeats))


if __name__ == "__main__":
    main()
