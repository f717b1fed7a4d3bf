"""Video and audio files: frames and speech to mp4 (H.264 + AAC), gif, PNG frames or WAV, written
atomically (a temporary file beside the target, renamed at the end)."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from jaxtalk import _io
from jaxtalk.render._plan import DEFAULT_FPS, check_fps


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
    fps = check_fps(fps)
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
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o777 & ~umask)  # mkdtemp's 0700 is for the temporary folder only
            if path.exists():
                import shutil

                shutil.rmtree(path)
            tmp.replace(path)
        finally:
            if tmp.exists():
                import shutil

                shutil.rmtree(tmp)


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
        # one frame of silence after the audio: round(duration · fps) frames can run up to half a
        # frame past it, and ffmpeg's -shortest would drop the last one; the file then ends with
        # the last frame
        audio, sample_rate = _checked_audio(audio, sample_rate)
        pad = np.zeros((int(np.ceil(sample_rate / fps)), *audio.shape[1:]), audio.dtype)
        write_wav(wav, np.concatenate([audio, pad]), sample_rate)
        lasts = (len(audio) + len(pad)) / sample_rate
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
            for k, f in enumerate(frames, start=1):
                if k / fps >= lasts:
                    raise ValueError(
                        f"frames: frame {k} starts at {k / fps:.3f} s, after the audio's end "
                        f"({len(audio) / sample_rate:.3f} s); expected audio as long as the frames"
                    )
                writer.send(np.ascontiguousarray(f))
        finally:
            writer.close()  # also on an error or Ctrl-C: ffmpeg is stopped, the temporary file removed


def is_complete(path: str | Path) -> bool:
    """Whether `path` is a whole video this module could have written: an mp4 that ffmpeg decodes
    from end to end without a complaint, a gif whose frames all read, or a folder of PNG frames
    that all read. A truncated or empty file, or a missing one, is not."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".mp4":
        import subprocess

        import imageio_ffmpeg

        if not path.is_file() or path.stat().st_size == 0:
            return False
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-nostdin", "-v", "error", "-i", str(path),
               "-map", "0:v:0", "-f", "null", "-"]  # fmt: skip
        done = subprocess.run(cmd, capture_output=True, text=True, errors="replace")
        return done.returncode == 0 and not done.stderr.strip()
    import imageio.v3 as iio

    if suffix == ".gif":
        files = [path] if path.is_file() else []
    else:
        files = sorted(path.glob("frame_*.png")) if path.is_dir() else []
    if not files:
        return False
    try:
        for f in files:
            iio.imread(f, index=None)
    except Exception:  # any reader's complaint means the file is damaged: it is rendered again
        return False
    return True
