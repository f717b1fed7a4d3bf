"""``python -m jaxtalk.render``: text, recorded audio or an alignment → a talking-head video.

Conventions as in the engine: images are (H, W, 3) floats in [0, 1] until the video writer, which
takes uint8; times in seconds.

**Frame synthesis** at each frame time t, between the two segments whose centres enclose t
(sᵢ, sᵢ₊₁ with linear weight w = (t − cᵢ) / (cᵢ₊₁ − cᵢ)):

- ``coarticulated`` (default): both viseme images are warped directly onto the coarticulated shape
  (the dominance blend of the PCs, paper eq. 12, reconstructed to points) and blended with w: one
  resampling per image.
- ``paper``: the paper's §6.1: a linear morph at w, then the further warp from its linear shape
  onto the coarticulated shape: two resamplings, so slightly softer.
- ``linear``: the morph at w alone (the paper's trivial baseline).
- ``crossfade``: the two images cross-dissolved with w (no warp).
- ``nearest``: the image of the segment t falls in (a step function).

Frames are made in fixed-size chunks with one jitted, vmapped function (the last chunk padded)
and streamed to ffmpeg as they are made, so memory does not grow with the utterance; the output is
written to a temporary file beside the target and renamed at the end.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxtalk import _checks, _io, coarticulation, morph
from jaxtalk import phones as _phones
from jaxtalk import warp as _warp
from jaxtalk.head import Head, load_default

MODES = ("coarticulated", "paper", "linear", "crossfade", "nearest")
DEFAULT_FPS = 25.0
CHUNK = 16


@dataclasses.dataclass(frozen=True)
class Plan:
    """Per-frame inputs of the synthesis: (T,) arrays."""

    times: np.ndarray
    v0: np.ndarray  # viseme index of the segment at or before t (by centre)
    v1: np.ndarray  # and after it
    weight: np.ndarray  # linear weight of v1
    nearest: np.ndarray  # viseme index of the segment t falls in
    targets: np.ndarray  # (T, 22, 2) coarticulated shape


def frame_times(duration: float, fps: float) -> np.ndarray:
    """Times of the frames of a video of `duration` seconds: n = round(duration · fps) frames."""
    fps = _check_fps(fps)
    n = max(1, round(duration * fps))
    return np.arange(n) / fps


def coarticulation_for(head: Head, params=None):
    """The dominance parameters and PC targets the renderer uses for `head`.

    `params`: None for the head's fitted parameters (``coarticulation.npz`` in its folder) or, if it
    has none, the uniform defaults; ``"uniform"`` for the uniform defaults (α = 1, θ = 30, c = 1);
    a `FittedParams`, a path to a parameter file, or a `DominanceParams` (with the head's static
    targets). Returns `(DominanceParams, targets (n_visemes, k) or None)`.
    """
    model = head.shape_model
    if params is None:
        params = head.fitted if head.fitted is not None else "uniform"
    if isinstance(params, str | Path):
        if str(params) == "uniform":
            return coarticulation.default_params(len(_phones.VISEMES), model.n_components), None
        params = coarticulation.FittedParams.load(params)
    if isinstance(params, coarticulation.FittedParams):
        return params.for_shape_model(model, head.size, where="params")
    if isinstance(params, coarticulation.DominanceParams):
        return params, None
    raise ValueError(f"params: expected None, 'uniform', a parameter file or DominanceParams, got {params!r}")


def plan(utterance, head: Head, *, fps: float = DEFAULT_FPS, params=None) -> Plan:
    """Which visemes, weights and target shapes every frame of `utterance` uses.

    `params`: the coarticulation parameters (see `coarticulation_for`; default the head's fitted ones).
    """
    model = head.shape_model
    stack_points = head.stack_points()  # the images are not needed to plan, only to synthesise
    vis = np.array([_phones.VISEME_INDEX[p.label] for p in utterance.phones], np.int32)
    starts = np.array([p.start for p in utterance.phones])
    ends = np.array([p.end for p in utterance.phones])
    centres = 0.5 * (starts + ends)
    times = frame_times(utterance.duration, fps)
    i = np.clip(np.searchsorted(centres, times, side="right") - 1, 0, len(vis) - 1)
    i1 = np.minimum(i + 1, len(vis) - 1)
    span = np.where(i1 > i, centres[i1] - centres[i], 1.0)
    w = np.clip((times - centres[i]) / span, 0.0, 1.0)
    w = np.where(times < centres[0], 0.0, w)
    inside = np.clip(np.searchsorted(starts, times, side="right") - 1, 0, len(vis) - 1)
    params, fitted_targets = coarticulation_for(head, params)
    params = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), params)
    if fitted_targets is None:
        targets_pc = np.asarray(model.project(stack_points.reshape(len(_phones.VISEMES), -1)), np.float32)
    else:
        targets_pc = np.asarray(fitted_targets, np.float32)
    # padded to power-of-two lengths, so that one compiled blend serves every sentence up to twice
    # its length (and JAX's persistent cache serves a new sentence without a compile: 0.5 s)
    segments = coarticulation.Segments.create(vis, starts, ends, dtype=jnp.float32, pad_to=_bucket(len(vis)))
    padded = np.concatenate([times, np.full(_bucket(len(times)) - len(times), times[-1])])
    pcs = coarticulation.blend(segments, targets_pc, params, padded.astype(np.float32))
    shapes = np.asarray(model.reconstruct(pcs))[: len(times)]
    return Plan(times, vis[i], vis[i1], w.astype(np.float32), vis[inside], shapes.astype(np.float32))


def _bucket(n: int, smallest: int = 64) -> int:
    """The power of two (at least `smallest`) that `n` items are padded to."""
    return max(smallest, 1 << (max(n, 1) - 1).bit_length())


@dataclasses.dataclass
class Synthesiser:
    """Compiled frame synthesis for one head, mode, kernel and grid; reuse it across utterances."""

    head: Head
    mode: str = "coarticulated"
    kernel: str = "imq"
    grid: int | str = "auto"
    chunk: int = CHUNK

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode: expected one of {', '.join(MODES)}, got {self.mode!r}")
        if self.kernel not in _warp.KERNELS:
            raise ValueError(f"kernel: expected one of {', '.join(_warp.KERNELS)}, got {self.kernel!r}")
        images, points = self.head.stack()
        # The frames are uint8 in the end and the head's images are PNGs: sampling them as uint8
        # and rounding inside the program moves a quarter of the bytes of float32 images.
        self._images = jnp.asarray(np.clip(np.round(np.asarray(images) * 255.0), 0, 255).astype(np.uint8))
        self._points = jnp.asarray(points, jnp.float32)
        h, w = self.head.size
        self._shape = (h, w)
        self._stride = _warp._resolve_grid(self.grid, h, w)
        # One static dense window for the whole head, around the sharp kernels (the lips) of every
        # viseme and fitted target, with room to spare for coarticulated shapes: compiled once, no
        # per-frame placement.
        shapes = [np.asarray(points)]
        if self.head.fitted is not None:
            model = self.head.shape_model
            shapes.append(np.asarray(model.reconstruct(jnp.asarray(self.head.fitted.targets))))
        self._window = _warp.window_for(self._shape, self._stride, np.concatenate(shapes), self.head.anchors)
        self._anchors = jnp.asarray(self.head.anchors, jnp.float32)
        # Two programs per chunk when there is a window: the solve and the small fields, then the
        # maps, the sampling and the blend (`warp.window_fields` says why they are kept apart).
        self._fields = jax.jit(jax.vmap(self._solve))
        self._draw = jax.jit(jax.vmap(self._one))
        # The paper mode's second warp is a program (pair) of its own: compiled into one program
        # with the morph, XLA's CPU runtime deadlocked on some inputs (every worker idle, the
        # result never ready) with jaxlib 0.10.2. That was most likely LAPACK's solve, which
        # also hung from two threads and which the warps no longer use (`warp._linear_solve`);
        # the split is kept, as it costs no measurable time.
        self._fix_fields = jax.jit(jax.vmap(self._solve_fix))
        self._fix = jax.jit(jax.vmap(self._correct))

    @property
    def _warps(self) -> bool:
        return self.mode in ("coarticulated", "paper", "linear")

    def _linear(self, v0, v1, weight):
        return (1 - weight) * self._points[v0] + weight * self._points[v1]

    def _dest(self, v0, v1, weight, target):
        """The shape both visemes are warped onto: coarticulated, or linear (linear, paper)."""
        return target if self.mode == "coarticulated" else self._linear(v0, v1, weight)

    def _maps(self, fields, v0, v1, weight, target):
        """The two backward maps of a frame, from its fields (windowed) or directly."""
        if self._window is not None:
            return morph._maps_from_fields(fields, self._shape, self._stride, self._window)
        dest = self._dest(v0, v1, weight, target)
        args = (self._anchors, self._shape, self.kernel, self._stride, None, None)
        return morph._two_maps(self._points[v0], self._points[v1], dest, *args)

    def _solve(self, v0, v1, weight, target):
        """The frame's RBF solve and small fields (windowed heads only)."""
        if self._window is None or not self._warps:
            return ()
        dest = self._dest(v0, v1, weight, target)
        args = (self._anchors, self._shape, self.kernel, self._stride, None, self._window)
        return morph._two_fields(self._points[v0], self._points[v1], dest, *args)

    def _one(self, v0, v1, weight, nearest, target, fields):
        """One frame: uint8 (H, W, 3), or in ``paper`` mode the float linear morph (0 … 255)."""
        if self.mode == "nearest":
            return self._images[nearest]
        img0, img1 = self._images[v0], self._images[v1]
        if self.mode == "crossfade":
            out = (1 - weight) * img0.astype(jnp.float32) + weight * img1.astype(jnp.float32)
            return _to_uint8(out)
        m0, m1 = self._maps(fields, v0, v1, weight, target)
        out = morph._blend_warped(img0, img1, m0, m1, weight)
        return out if self.mode == "paper" else _to_uint8(out)

    def _solve_fix(self, v0, v1, weight, target):
        if self._window is None:
            return ()
        rbf = _warp._warp_rbf(self._linear(v0, v1, weight), target, self._anchors, self.kernel, None)
        return _warp.window_fields(rbf, self._shape, self._stride, self._window)

    def _correct(self, image, v0, v1, weight, target, fields):
        """The paper's further warp (§6.1) from the linear shape onto the coarticulated one."""
        if self._window is not None:
            disp = _warp.compose_window(fields, self._shape, self._stride, self._window)
            coords = _warp._pixel_coords(*self._shape, disp.dtype) + disp
        else:
            args = (self._anchors, self._shape, self.kernel, self._stride, None, None)
            coords = _warp._map_from(self._linear(v0, v1, weight), target, *args)
        return _to_uint8(_warp.sample_bilinear(image, coords))

    def _chunk(self, p: Plan, a: int):
        idx = np.arange(a, a + self.chunk).clip(max=len(p.times) - 1)  # pad the last chunk
        v0, v1, weight = jnp.asarray(p.v0[idx]), jnp.asarray(p.v1[idx]), jnp.asarray(p.weight[idx])
        target = jnp.asarray(p.targets[idx])
        fields = self._fields(v0, v1, weight, target)
        out = self._draw(v0, v1, weight, jnp.asarray(p.nearest[idx]), target, fields)
        if self.mode == "paper":
            out = self._fix(out, v0, v1, weight, target, self._fix_fields(v0, v1, weight, target))
        return out

    def frames(self, p: Plan) -> Iterator[np.ndarray]:
        """uint8 (H, W, 3) frames of `p`, made `chunk` at a time.

        The next chunk is dispatched before this one is handed over, so that synthesis runs while
        the consumer (the video encoder) works.
        """
        n = len(p.times)
        pending = self._chunk(p, 0) if n else None
        for a in range(0, n, self.chunk):
            current = pending
            pending = self._chunk(p, a + self.chunk) if a + self.chunk < n else None
            yield from np.asarray(current)[: min(self.chunk, n - a)]


def _to_uint8(values: jax.Array) -> jax.Array:
    """Round 0 … 255 floats to uint8."""
    return jnp.clip(values + 0.5, 0, 255).astype(jnp.uint8)


@functools.cache
def _cache_dir() -> str:
    path = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "jaxtalk" / "jax"
    path.mkdir(parents=True, exist_ok=True)
    return str(path)


def enable_compilation_cache() -> None:
    """JAX's persistent compilation cache, so a second run does not recompile."""
    try:
        jax.config.update("jax_compilation_cache_dir", _cache_dir())
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    except (OSError, AttributeError):  # an unwritable home only costs the recompile
        pass


def write_video(path: str | Path, frames, audio: np.ndarray, sample_rate: int, *, fps: float = DEFAULT_FPS,
                overwrite: bool = False, size: tuple[int, int] | None = None) -> None:  # fmt: skip
    """Write frames (an iterable of uint8 (H, W, 3)) and audio to `path`, atomically.

    ``.mp4``: H.264 yuv420p with AAC audio (the ffmpeg binary of imageio-ffmpeg); ``.gif``: frames
    only; a path without suffix or ending in ``/``: a folder of PNG frames. A WAV of the audio can be
    written beside with `write_wav`.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".mp4", ".gif", ""):
        raise ValueError(
            f"{path}: cannot write {suffix!r} files; expected .mp4, .gif or a folder for PNG frames"
        )
    fps = _check_fps(fps)
    frames = _checked_frames(frames)
    if suffix == ".mp4":
        _write_mp4(path, frames, audio, sample_rate, fps, overwrite)
    elif suffix == ".gif":
        import imageio.v3 as iio

        with _io.atomic_path(path, overwrite=overwrite) as tmp:
            iio.imwrite(tmp, np.stack(list(frames)), extension=".gif", duration=1000 / fps, loop=0)
    elif suffix == "":
        import imageio.v3 as iio

        if path.exists() and any(path.iterdir()) and not overwrite:
            raise ValueError(f"{path}: exists and is not empty (use --force to overwrite)")
        parent = path.parent if str(path.parent) else Path(".")
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=parent))
        try:
            for k, f in enumerate(frames):
                iio.imwrite(tmp / f"frame_{k:06d}.png", f)
            if path.exists():
                import shutil

                shutil.rmtree(path)
            tmp.replace(path)
        finally:
            if tmp.exists():
                import shutil

                shutil.rmtree(tmp)


def _check_fps(fps) -> float:
    try:
        value = float(fps)
    except (TypeError, ValueError):
        value = float("nan")
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"fps: expected a positive number of frames per second, got {fps!r}")
    return value


def _checked_frames(frames) -> Iterator[np.ndarray]:
    """`frames` as uint8 (H, W, 3) arrays, all of the first one's size; a `ValueError` names the
    first frame that is not (before anything of it reaches the encoder), or says there was none."""
    if isinstance(frames, np.ndarray) and frames.ndim != 4:
        raise ValueError(f"frames: expected (T, H, W, 3) uint8 frames, got an array of shape {frames.shape}")
    shape = None
    k = -1
    for k, frame in enumerate(frames):
        f = np.asarray(frame)
        if f.dtype != np.uint8 or f.ndim != 3 or f.shape[2] != 3:
            got = f"{f.dtype} of shape {f.shape}"
            raise ValueError(f"frames[{k}]: expected a uint8 (H, W, 3) image, got {got}")
        if shape is None:
            shape = f.shape
        elif f.shape != shape:
            raise ValueError(f"frames[{k}]: expected the size of frame 0, {shape}, got {f.shape}")
        yield f
    if k < 0:
        raise ValueError("frames: expected at least one frame, got none")


def _checked_audio(audio, sample_rate) -> tuple[np.ndarray, int]:
    if isinstance(sample_rate, bool) or not isinstance(sample_rate, int | np.integer) or sample_rate <= 0:
        raise ValueError(
            f"sample_rate: expected a positive integer (samples per second), got {sample_rate!r}"
        )
    a = np.asarray(audio)  # kept in its dtype: int16 samples are written as they are, not clipped
    if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
        raise ValueError(f"audio: expected an array of samples, got dtype {a.dtype}")
    if a.ndim not in (1, 2) or a.shape[0] == 0:
        raise ValueError(f"audio: expected (n,) or (n, channels) samples with n ≥ 1, got shape {a.shape}")
    if np.issubdtype(a.dtype, np.floating) and not np.isfinite(a).all():
        raise ValueError("audio: expected finite samples, found NaN or infinity")
    return a, int(sample_rate)


def write_wav(path: str | Path, audio: np.ndarray, sample_rate: int, *, overwrite: bool = False) -> None:
    """Write `audio` ((n,) or (n, channels) floats in [−1, 1]) as 16-bit PCM WAV, atomically."""
    import soundfile

    audio, sample_rate = _checked_audio(audio, sample_rate)
    with _io.atomic_path(path, overwrite=overwrite) as tmp:
        soundfile.write(str(tmp), audio, sample_rate, subtype="PCM_16", format="WAV")


def _write_mp4(path: Path, frames, audio, sample_rate, fps, overwrite) -> None:
    import imageio_ffmpeg

    frames = iter(frames)
    first = next(frames)
    h, w = first.shape[:2]
    with tempfile.TemporaryDirectory() as tmpdir, _io.atomic_path(path, overwrite=overwrite) as tmp:
        wav = Path(tmpdir) / "audio.wav"
        write_wav(wav, audio, sample_rate)
        # crf 18 is visually lossless; preset veryfast encodes 2.6x faster than medium for files
        # about 8 % larger (204 frames at 256²: 0.28 s against 0.74 s)
        writer = imageio_ffmpeg.write_frames(
            str(tmp), (w, h), fps=fps, codec="libx264", pix_fmt_out="yuv420p", quality=None,
            bitrate=None, macro_block_size=2, audio_path=str(wav), audio_codec="aac",
            output_params=["-crf", "18", "-preset", "veryfast", "-shortest", "-movflags", "+faststart",
                           "-fflags", "+bitexact", "-flags:v", "+bitexact", "-flags:a", "+bitexact"],
            ffmpeg_log_level="error",
        )  # fmt: skip
        writer.send(None)
        try:
            writer.send(np.ascontiguousarray(first))
            for f in frames:
                writer.send(np.ascontiguousarray(f))
        finally:
            writer.close()  # also on an error or Ctrl-C: ffmpeg is stopped, the temporary file removed


@dataclasses.dataclass
class Rendering:
    """What `say` returns: the frames (uint8), the utterance (audio, phones, words) and the plan."""

    frames: np.ndarray
    utterance: object
    plan: Plan
    fps: float


def say(text: str, head: Head | str | None = None, *, mode: str = "coarticulated", fps: float = DEFAULT_FPS,
        voice: str | None = None, rate: int | None = None, params=None) -> Rendering:  # fmt: skip
    """Say `text` with a head (default: the shipped GRID head) and return frames, audio and timeline."""
    from jaxtalk import speech

    _check_fps(fps)
    _checks.choice(mode, "mode", MODES)
    utt = speech.say_text(text, voice=voice, rate=rate)
    return render_utterance(utt, head, mode=mode, fps=fps, params=params)


def render_utterance(utterance, head: Head | str | None = None, *, mode: str = "coarticulated",
                     fps: float = DEFAULT_FPS, params=None) -> Rendering:  # fmt: skip
    head = _head(head)
    p = plan(utterance, head, fps=fps, params=params)
    frames = np.stack(list(Synthesiser(head, mode=mode).frames(p)))
    return Rendering(frames, utterance, p, fps)


def _head(head) -> Head:
    if head is None:
        return load_default()
    return head if isinstance(head, Head) else Head.load(head)


# ------------------------------------------------------------------------------ command line


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m jaxtalk.render", description=__doc__.split("\n")[0])
    src = p.add_argument_group("what to say (one of)")
    src.add_argument("--text", help="text to speak with the TTS engine")
    src.add_argument("--audio", help="your own recording; with --alignment or --transcript")
    src.add_argument("--alignment", help="phone alignment of --audio (.TextGrid, .lab, GRID .align)")
    src.add_argument("--transcript", help="what --audio says (force-aligned with pocketsphinx)")
    src.add_argument(
        "--manifest", help="a .csv or .jsonl of jobs, one output per row (fields as the options)"
    )
    p.add_argument("-o", "--out", help="output: .mp4 (with audio), .gif, or a folder for PNG frames")
    p.add_argument("--config", help="TOML file of defaults (see configs/render.toml)")
    p.add_argument("--head", help="head folder (default: the shipped GRID s1 head)")
    p.add_argument("--voice", help="espeak-ng voice (default en-us)")
    p.add_argument("--rate", type=int, help="speaking rate, words per minute (default 175)")
    p.add_argument("--fps", type=float, help="frames per second (default 25)")
    p.add_argument("--size", type=int, help="video height in pixels (default: the head's own, 256)")
    p.add_argument("--mode", help=f"frame synthesis: {', '.join(MODES)} (default coarticulated)")
    p.add_argument("--kernel", help="RBF kernel: imq (default), gaussian, tps")
    p.add_argument("--grid", help="coarse-grid stride in pixels, or auto (default)")
    p.add_argument("--params", help="coarticulation parameter file (python -m fitting), or 'uniform' "
                   "(default: the head's fitted parameters)")  # fmt: skip
    p.add_argument("--timeline", help="also write the phones and visemes with times (.json or .tsv)")
    p.add_argument("--wav", help="also write the audio as a WAV file")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress or summary")
    return p


DEFAULTS = {"head": "", "voice": "", "rate": 0, "fps": DEFAULT_FPS, "size": 0, "mode": "coarticulated",
            "kernel": "imq", "grid": "auto", "params": ""}  # fmt: skip


def _apply_config(args, parser) -> None:
    """Fill unset options from --config (or the built-in defaults, which configs/render.toml lists)."""
    values = dict(DEFAULTS)
    if args.config:
        import tomllib

        try:
            loaded = tomllib.loads(Path(args.config).read_text(encoding="utf-8"))
        except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
            parser.error(f"--config: cannot read {args.config} ({err})")
        unknown = set(loaded) - set(DEFAULTS)
        if unknown:
            parser.error(
                f"--config: {args.config} has unknown keys {sorted(unknown)}; known: {sorted(DEFAULTS)}"
            )
        values.update(loaded)
    for key, value in values.items():
        if getattr(args, key) is None:
            setattr(args, key, value if value not in ("", 0) else None)
    args.fps = float(DEFAULT_FPS if args.fps is None else args.fps)
    args.mode = args.mode or "coarticulated"
    args.kernel = args.kernel or "imq"
    args.grid = str(args.grid or "auto")


def _check_args(args, parser) -> None:
    if args.fps <= 0 or args.fps > 240:
        parser.error(f"--fps: expected a rate in (0, 240], got {args.fps}")
    if args.mode not in MODES:
        parser.error(f"--mode: expected one of {', '.join(MODES)}, got {args.mode!r}")
    if args.kernel not in _warp.KERNELS:
        parser.error(f"--kernel: expected one of {', '.join(_warp.KERNELS)}, got {args.kernel!r}")
    if args.grid == "auto":
        pass
    else:
        try:
            args.grid = int(args.grid)
            if args.grid < 1:
                raise ValueError
        except ValueError:
            parser.error(f"--grid: expected a positive integer or auto, got {args.grid!r}")
    suffix = Path(args.out or "x.mp4").suffix.lower()
    if suffix not in (".mp4", ".gif", ""):
        parser.error(f"--out: cannot write {suffix!r} files; expected .mp4, .gif or a folder name")
    if args.manifest:
        if args.text is not None or args.audio is not None or args.out:
            parser.error(
                "--manifest gives the inputs and outputs itself: no --text, --audio or --out with it"
            )
        return
    if not args.out:
        parser.error("-o/--out is required (or give --manifest)")
    given = [x for x in (args.text is not None, args.audio is not None) if x]
    if len(given) != 1:
        parser.error("give --text, or --audio with --alignment or --transcript")
    if args.text is not None and (args.alignment or args.transcript):
        parser.error("--alignment and --transcript go with --audio, not --text")
    if args.audio is not None and bool(args.alignment) == bool(args.transcript):
        parser.error("--audio needs exactly one of --alignment or --transcript")
    for out in (args.out, args.timeline, args.wav):
        if (
            out
            and Path(out).exists()
            and not args.force
            and (Path(out).is_file() or any(Path(out).iterdir()))
        ):
            parser.error(f"{out}: exists already (use --force to overwrite)")


def _render_job(job: dict, synths: dict, heads: dict, quiet: bool) -> str:
    """Render one job (a dict of the command-line fields); returns the summary line."""
    from jaxtalk import speech

    head_key = (job.get("head") or "", int(job.get("size") or 0))
    if head_key not in heads:
        loaded = _head(head_key[0] or None)
        heads[head_key] = loaded.resized(head_key[1]) if head_key[1] else loaded
    head = heads[head_key]
    if job.get("text") is not None:
        utt = speech.say_text(job["text"], voice=job.get("voice"), rate=job.get("rate"))
    elif job.get("alignment"):
        utt = speech.from_alignment(job["audio"], job["alignment"])
    else:
        utt = speech.from_transcript(job["audio"], job["transcript"])
    key = (head_key, job["mode"], job["kernel"], job["grid"])
    if key not in synths:  # one compile per head and settings, reused by every job
        grid = job["grid"] if job["grid"] == "auto" else int(job["grid"])
        synths[key] = Synthesiser(head, mode=job["mode"], kernel=job["kernel"], grid=grid)
    fps = float(job["fps"])
    params = job.get("params") or None
    if params is not None and params not in ("uniform",):
        key_p = ("params", params)
        if key_p not in heads:
            heads[key_p] = coarticulation.FittedParams.load(params)
        params = heads[key_p]
    p = plan(utt, head, fps=fps, params=params)
    frames = synths[key].frames(p)
    if not quiet and sys.stderr.isatty() and len(p.times) > 2 * fps:
        frames = _progress(frames, len(p.times))
    force = bool(job.get("force"))
    write_video(job["out"], frames, utt.audio, utt.sample_rate, fps=fps, overwrite=force)
    if job.get("timeline"):
        with _io.atomic_path(job["timeline"], overwrite=force) as tmp:
            speech.write_timeline(tmp, utt, sound_file=job.get("wav"))
    if job.get("wav"):
        write_wav(job["wav"], utt.audio, utt.sample_rate, overwrite=force)
    return (f"wrote {job['out']}: {len(p.times)} frames at {fps:g} fps, {utt.duration:.2f} s, "
            f"{len(utt.phones)} phones, head {head.name!r}, mode {job['mode']}")  # fmt: skip


JOB_FIELDS = (
    "text", "audio", "alignment", "transcript", "out", "head", "voice", "rate", "fps", "size", "mode",
    "kernel", "grid", "params", "timeline", "wav", "force",
)  # fmt: skip


def read_manifest(path: str | Path) -> list[dict]:
    """Rows of a .csv (header line of field names) or .jsonl manifest, as job dicts.

    Raises `ValueError` naming the file and row for an unreadable row or an unknown field.
    """
    import csv
    import json

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: manifest not found")
    rows: list[tuple[int, dict]] = []
    if p.suffix.lower() == ".csv":
        with p.open(newline="", encoding="utf-8") as f:
            for k, row in enumerate(csv.DictReader(f), start=2):
                fields = {key.strip(): v.strip() for key, v in row.items() if key is not None and v}
                rows.append((k, fields))
    elif p.suffix.lower() in (".jsonl", ".ndjson"):
        for k, line in enumerate(p.read_text(encoding="utf-8").splitlines(), start=1):
            if line.strip():
                try:
                    row = json.loads(line)
                except json.JSONDecodeError as err:
                    raise ValueError(f"{p}:{k}: not a JSON object ({err.msg})") from None
                if not isinstance(row, dict):
                    raise ValueError(f"{p}:{k}: expected a JSON object of fields")
                rows.append((k, row))
    else:
        raise ValueError(f"{p}: expected a .csv or .jsonl manifest")
    jobs = []
    for k, row in rows:
        unknown = set(row) - set(JOB_FIELDS)
        if unknown:
            raise ValueError(f"{p}:{k}: unknown fields {sorted(unknown)}; known: {', '.join(JOB_FIELDS)}")
        row["_row"] = k
        jobs.append(row)
    if not jobs:
        raise ValueError(f"{p}: no jobs in the manifest")
    return jobs


def main(argv: list[str] | None = None) -> int:
    import warnings

    # imageio-ffmpeg starts ffmpeg with subprocess (fork + exec at once): JAX's warning does not apply
    warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
    _io.plain_warnings()
    parser = _parser()
    args = parser.parse_args(argv)
    _apply_config(args, parser)
    _check_args(args, parser)
    enable_compilation_cache()
    synths: dict = {}
    heads: dict = {}
    defaults = {
        f: getattr(args, f)
        for f in JOB_FIELDS
        if f not in ("text", "audio", "alignment", "transcript", "out")
    }
    if args.manifest:
        return _run_manifest(args, defaults, synths, heads)
    job = {**defaults, **{f: getattr(args, f) for f in ("text", "audio", "alignment", "transcript", "out")}}
    try:
        line = _render_job(job, synths, heads, args.quiet)
    except KeyboardInterrupt:
        print("error: interrupted; no output written", file=sys.stderr)
        return 130
    except (ValueError, RuntimeError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(line)
    return 0


def _run_manifest(args, defaults: dict, synths: dict, heads: dict) -> int:
    try:
        jobs = read_manifest(args.manifest)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    failed = []
    for job in jobs:
        row = job.pop("_row")
        full = {**defaults, **{k: v for k, v in job.items() if v not in (None, "")}}
        where = f"{args.manifest}:{row}"
        try:
            if not full.get("out"):
                raise ValueError("no 'out' field")
            if sum(1 for f in ("text", "audio") if full.get(f)) != 1:
                raise ValueError("give exactly one of 'text' or 'audio' (with 'alignment' or 'transcript')")
            if full.get("audio") and bool(full.get("alignment")) == bool(full.get("transcript")):
                raise ValueError("'audio' needs exactly one of 'alignment' or 'transcript'")
            if full.get("mode") not in MODES:
                raise ValueError(f"mode: expected one of {', '.join(MODES)}, got {full.get('mode')!r}")
            for key in ("rate", "size"):
                if full.get(key) is not None:
                    full[key] = int(full[key])
            line = _render_job(full, synths, heads, args.quiet)
            if not args.quiet:
                print(f"{where}: {line}")
        except KeyboardInterrupt:
            print("error: interrupted; the current output was not written", file=sys.stderr)
            return 130
        except (ValueError, RuntimeError, OSError) as err:
            failed.append((where, str(err)))
            print(f"error: {where}: {err}", file=sys.stderr)
    print(
        f"{len(jobs) - len(failed)} of {len(jobs)} jobs rendered", file=sys.stderr if failed else sys.stdout
    )
    for where, why in failed:
        print(f"  failed {where}: {why}", file=sys.stderr)
    return 1 if failed else 0


def _progress(frames, total):
    try:
        from tqdm import tqdm
    except ImportError:  # no progress bar without tqdm; the render itself is unaffected
        yield from frames
        return
    yield from tqdm(frames, total=total, unit="frame", leave=False)


if __name__ == "__main__":
    sys.exit(main())
