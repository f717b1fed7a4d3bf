"""Fragmented MP4 as it is made: frames and speech → H.264 + AAC in fragments of one frame each.

The browser plays it through Media Source Extensions while later frames are still being made:
ffmpeg writes an empty ``moov`` (the init segment) first, then a ``moof`` + ``mdat`` pair for every
frame's duration, the audio interleaved by time, so the first frame leaves the server as soon as it
is encoded. (A duration, not ``frag_every_frame``: fragments of one sample cannot know its length,
and ffmpeg then writes decode times that jump.) One container holds both tracks, so the browser's
clock keeps them in sync; the AAC encoder's priming delay shifts both tracks alike.

`fragments` reads a stream of boxes back (`Fragments`), for the load test and the benchmark:
which bytes carried which video frames.
"""

from __future__ import annotations

import struct
import subprocess
import tempfile
import threading
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

#: The MIME type the page gives Media Source Extensions: H.264 High profile, level 3.1, and AAC-LC.
MIME = 'video/mp4; codecs="avc1.64001F, mp4a.40.2"'
#: The video track of every stream (ffmpeg numbers the tracks in the order they are mapped).
VIDEO_TRACK = 1


class Cancelled(Exception):
    """The client went away; the stream was stopped."""


def encode(frames: Iterable[np.ndarray], count: int, audio: np.ndarray, sample_rate: int, fps: float,
           size: tuple[int, int], emit: Callable[[bytes], None],
           cancelled: Callable[[], bool] = lambda: False) -> int:  # fmt: skip
    """Encode `count` `frames` (uint8 (H, W, 3), `size` = (H, W)) with `audio` as fragmented MP4,
    handing each piece of output to `emit` as ffmpeg writes it. Returns the number of frames.

    The audio is cut or padded with silence to the frames' length, so both tracks end together
    (ffmpeg's ``-shortest`` drops frames in fragmented output). Called on a worker thread; `emit`
    is called on a reader thread of its own. `cancelled` is asked before every frame: when it says
    True, ffmpeg is killed and `Cancelled` raised.
    """
    import imageio_ffmpeg

    from jaxtalk.render import write_wav

    h, w = size
    samples = round(count / fps * sample_rate)
    audio = np.asarray(audio)[:samples]
    audio = np.pad(audio, [(0, samples - len(audio))] + [(0, 0)] * (audio.ndim - 1))
    with tempfile.TemporaryDirectory(prefix="jaxtalk-stream-") as tmp:
        wav = Path(tmp) / "speech.wav"
        write_wav(wav, audio, sample_rate)
        # zerolatency: no lookahead and no B-frames, so each frame leaves the encoder at once;
        # one thread each, so that simultaneous streams share the cores evenly
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-nostdin", "-v", "error",
               "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-framerate", f"{fps:g}", "-i", "-",
               "-i", str(wav), "-map", "0:v:0", "-map", "1:a:0",
               "-c:v", "libx264", "-preset", "ultrafast", "-tune", "zerolatency", "-crf", "20",
               "-profile:v", "high", "-level:v", "3.1", "-pix_fmt", "yuv420p", "-threads", "1",
               "-c:a", "aac", "-b:a", "96k",
               "-movflags", "empty_moov+default_base_moof", "-frag_duration", str(round(1e6 / fps)),
               "-f", "mp4", "-"]  # fmt: skip
        proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        errors: list[bytes] = []

        def read() -> None:
            while piece := proc.stdout.read1(1 << 16):
                emit(piece)

        reader = threading.Thread(target=read, name="jaxtalk-stream-reader", daemon=True)
        reader.start()
        drain = threading.Thread(target=lambda: errors.append(proc.stderr.read()), daemon=True)
        drain.start()
        n = 0
        try:
            for frame in frames:
                if cancelled():
                    raise Cancelled
                proc.stdin.write(np.ascontiguousarray(frame).tobytes())
                n += 1
            proc.stdin.close()
        except BaseException as err:
            proc.kill()
            proc.wait()
            reader.join()
            drain.join()
            if isinstance(err, Cancelled) or (isinstance(err, OSError) and cancelled()):
                raise Cancelled from None
            if isinstance(err, OSError):  # a broken pipe: ffmpeg stopped reading its frames
                raise RuntimeError(f"ffmpeg stopped: {_last_line(errors)}") from None
            raise
        reader.join()
        drain.join()
        if proc.wait() != 0:
            raise RuntimeError(f"ffmpeg failed: {_last_line(errors)}")
    return n


def _last_line(errors: list[bytes]) -> str:
    lines = b"".join(errors).decode("utf-8", "replace").strip().splitlines()
    return lines[-1] if lines else "no message"


class Fragments:
    """Reads a fragmented MP4 as its bytes arrive: `feed` bytes, get how many video frames the
    fragments completed by them carried (a fragment is complete when its ``mdat`` has arrived)."""

    def __init__(self, track: int = VIDEO_TRACK) -> None:
        self._buffer = b""
        self._track = track
        self._pending = 0  # video samples of the last moof, counted when its mdat is complete
        self.frames = 0
        self.init = False  # whether the init segment (ftyp + moov) has arrived

    def feed(self, data: bytes) -> int:
        """Add `data`; return the number of video frames that became complete."""
        self._buffer += data
        before = self.frames
        while len(self._buffer) >= 8:
            size, kind = struct.unpack(">I4s", self._buffer[:8])
            header = 8
            if size == 1:
                if len(self._buffer) < 16:
                    break
                size = struct.unpack(">Q", self._buffer[8:16])[0]
                header = 16
            if size < header:
                raise ValueError(f"not a fragmented MP4: a {kind!r} box of {size} bytes")
            if len(self._buffer) < size:
                break
            body = self._buffer[header:size]
            self._buffer = self._buffer[size:]
            if kind == b"moov":
                self.init = True
            elif kind == b"moof":
                self._pending = self._samples(body)
            elif kind == b"mdat":
                self.frames += self._pending
                self._pending = 0
        return self.frames - before

    def _samples(self, moof: bytes) -> int:
        """Video samples in a ``moof``: the ``trun`` sample counts of the video track's ``traf``s."""
        total = 0
        for kind, traf in _boxes(moof):
            if kind != b"traf":
                continue
            track, count = None, 0
            for child, body in _boxes(traf):
                if child == b"tfhd":
                    track = struct.unpack(">I", body[4:8])[0]
                elif child == b"trun":
                    count += struct.unpack(">I", body[4:8])[0]
            if track == self._track:
                total += count
        return total


def _boxes(data: bytes):
    at = 0
    while at + 8 <= len(data):
        size, kind = struct.unpack(">I4s", data[at : at + 8])
        if size < 8:
            return
        yield kind, data[at + 8 : at + size]
        at += size
