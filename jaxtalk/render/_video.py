"""Video and audio files: frames and speech to mp4 (H.264 + AAC), gif, PNG frames or WAV, written
atomically (a temporary file beside the target, renamed at the end)."""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from jaxtalk import _io
from jaxtalk.plan import DEFAULT_FPS, check_fps


def write_video(path: str | Path, frames, audio: np.ndarray, sample_rate: int, *, fps: float = DEFAULT_FPS,
                overwrite: bool = False, size: tuple[int, int] | None = None) -> None:  # fmt: skip
    """Write frames (an iterable of uint8 (H, W, 3)) and audio to `path`, atomically.

    ``.mp4``: H.264 yuv420p with AAC audio (the ffmpeg binary of imageio-ffmpeg); ``.gif``: frames
    only; a path without suffix or ending in ``/``: a folder of PNG frames. A WAV of the audio can be
    written beside with `write_wav`.
    """
    path = check_video_path(path)
    fps = check_fps(fps)
    with _io.Outputs(overwrite=overwrite) as out:
        write_video_to(video_output(out, path), frames, audio, sample_rate, fps=fps)


def check_video_path(path: str | Path, where: str = "") -> Path:
    """`path` as a `Path`, or a `ValueError` (naming `where`) for a suffix no writer has."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".mp4", ".gif", ""):
        said = f"{where} {path}" if where else str(path)
        raise ValueError(
            f"{said}: cannot write {suffix!r} files; expected .mp4, .gif or a folder for PNG frames"
        )
    return path


def video_output(outputs: _io.Outputs, path: str | Path, where: str = "") -> Path:
    """The temporary path of the video `path` among a command's `outputs`: a folder for PNG
    frames, else a file."""
    path = check_video_path(path, where)
    return outputs.folder(path, where) if path.suffix == "" else outputs.file(path, where)


def write_video_to(tmp: Path, frames, audio: np.ndarray, sample_rate: int, *, fps: float) -> None:
    """Write the video at `tmp` itself, a temporary path of `video_output` (its suffix says the
    format; a folder takes PNG frames)."""
    frames = _checked_frames(frames)
    suffix = tmp.suffix.lower() if not tmp.is_dir() else ""
    if suffix == ".mp4":
        _write_mp4(tmp, frames, audio, sample_rate, fps)
    elif suffix == ".gif":
        import imageio.v3 as iio

        iio.imwrite(tmp, np.stack(list(frames)), extension=".gif", duration=1000 / fps, loop=0)
    else:
        import imageio.v3 as iio

        for k, f in enumerate(frames):
            iio.imwrite(tmp / f"frame_{k:06d}.png", f)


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


def _write_mp4(path: Path, frames, audio, sample_rate, fps) -> None:
    import subprocess
    from fractions import Fraction

    import imageio_ffmpeg

    frames = iter(frames)
    first = next(frames)
    h, w = first.shape[:2]
    audio, sample_rate = _checked_audio(audio, sample_rate)
    with tempfile.TemporaryDirectory() as tmpdir, tempfile.TemporaryFile() as log:
        wav = Path(tmpdir) / "audio.wav"
        # one frame of silence after the audio: round(duration · fps) frames can run up to half a
        # frame past it, and ffmpeg's -shortest would drop the last one; the file then ends with
        # the last frame
        pad = np.zeros((int(np.ceil(sample_rate / fps)), *audio.shape[1:]), audio.dtype)
        write_wav(wav, np.concatenate([audio, pad]), sample_rate)
        lasts = (len(audio) + len(pad)) / sample_rate
        # crf 18 is visually lossless; preset veryfast encodes 2.6x faster than medium for files
        # about 8 % larger (204 frames at 256²: 0.28 s against 0.74 s). yuv420p needs an even size.
        even = ["-vf", f"scale={w + w % 2}:{h + h % 2}"] if w % 2 or h % 2 else []
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-nostdin", "-y", "-v", "error",
               "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}",
               "-r", str(Fraction(fps).limit_denominator()), "-i", "-", "-i", str(wav),
               "-map", "0:v:0", "-map", "1:a:0", *even, "-c:v", "libx264", "-pix_fmt", "yuv420p",
               "-crf", "18", "-preset", "veryfast", "-c:a", "aac", "-shortest", "-movflags", "+faststart",
               "-fflags", "+bitexact", "-flags:v", "+bitexact", "-flags:a", "+bitexact", "-f", "mp4",
               str(path)]  # fmt: skip
        # process_group=0: ffmpeg in a group of its own, so that Ctrl-C reaches this process only,
        # which then stops it. (imageio-ffmpeg's preexec_fn=os.setpgrp does the same, but a
        # preexec_fn makes CPython run its fork hooks, and JAX's hook warns of a deadlock.)
        proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=log,
                                process_group=0)  # fmt: skip
        try:
            proc.stdin.write(np.ascontiguousarray(first).tobytes())
            for k, f in enumerate(frames, start=1):
                if k / fps >= lasts:
                    raise ValueError(
                        f"frames: frame {k} starts at {k / fps:.3f} s, after the audio's end "
                        f"({len(audio) / sample_rate:.3f} s); expected audio as long as the frames"
                    )
                proc.stdin.write(np.ascontiguousarray(f).tobytes())
            proc.stdin.close()
            code = proc.wait()
        except BrokenPipeError:
            code = proc.wait()
        except BaseException:  # an error or Ctrl-C: ffmpeg is stopped; the caller removes the file
            proc.kill()
            proc.wait()
            raise
        finally:
            if proc.stdin and not proc.stdin.closed:
                try:
                    proc.stdin.close()
                except BrokenPipeError:
                    pass
        if code != 0:
            log.seek(0)
            said = " ".join(log.read().decode(errors="replace").split())[-500:]
            raise RuntimeError(f"{path}: ffmpeg failed (exit code {code}): {said or 'no message'}")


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
