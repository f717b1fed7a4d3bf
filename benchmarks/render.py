"""Renderer speed and memory: ``python benchmarks/render.py [--quick]``.

1. Cold wall time of the command line (``python -m jaxtalk.render --text … -o …``) for ~10 s of
   speech in a fresh process: first with an empty compilation cache (a first run ever), then again
   (JAX's persistent cache warm, as for every later run), then another sentence of about the same
   length (what a new text costs once the cache is warm); and the phases of such a process
   (imports, TTS, head load + compile, synthesis + encoding), from timestamps a child prints.
2. Warm throughput of frame synthesis (frames per second and × real time at 25 fps), per mode,
   and of the default render's living face (the head's default mode with blinks and head motion), for
   the shipped head and each ``--head`` (for example one built with ``capture build --size 512``,
   or one that keeps its footage, ``capture footage``: its mode's takes decoded as it goes and
   decoded already).
3. Peak RSS of a full render to mp4 of a 1-minute and a 10-minute utterance, each in a fresh
   process (`resource.getrusage` of the child).

Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

SENTENCE = "Bob bought purple marbles, and the talking head says so with its lips. "
TEN_SECONDS = SENTENCE * 2 + "Then it smiles at the camera and waits."  # 10.7 s with espeak-ng
OTHER_TEN_SECONDS = (
    "Seven green apples lie on the kitchen table, and nobody has eaten one of them yet. "
    "Maybe tomorrow somebody will bake a pie with them."
)

CHILD = textwrap.dedent(
    """
    import json, sys, time
    t0 = time.perf_counter()
    import warnings; warnings.filterwarnings("ignore")
    from jaxtalk import render, speech
    from jaxtalk.head import load_default
    render.enable_compilation_cache()
    t1 = time.perf_counter()
    utt = speech.say_text(sys.argv[1])
    t2 = time.perf_counter()
    head = load_default()
    synth = render.Synthesiser(head)
    p = render.plan(utt, head)
    first = synth.frames(p)
    frame0 = next(first)
    t3 = time.perf_counter()
    import itertools
    frames = itertools.chain([frame0], first)  # streamed: never a list of every frame
    render.write_video(sys.argv[2], frames, utt.audio, utt.sample_rate, overwrite=True)
    t4 = time.perf_counter()
    import resource
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"import": t1 - t0, "tts": t2 - t1, "load+compile+first chunk": t3 - t2,
                      "synthesis+encoding": t4 - t3, "audio_s": utt.duration, "frames": len(p.times),
                      "rss": rss}))
    """
)


def child(text: str, out: str, env: dict | None = None) -> tuple[dict, float, float]:
    """Run the render in a fresh process; (phases, wall time, peak RSS MiB of that child)."""
    t = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, text, out], capture_output=True, text=True, check=True, env=env
    )
    wall = time.perf_counter() - t
    phases = json.loads(proc.stdout.strip().splitlines()[-1])
    return phases, wall, phases.pop("rss")


def text_of(seconds: float) -> str:
    # espeak-ng speaks SENTENCE in about 4.4 s at 175 wpm
    return SENTENCE * max(1, round(seconds / 4.4))


def warm_synthesis(head, utt) -> None:
    """Frames per second of every mode, and of the living face, for `head`, warm."""
    from jaxtalk import living, render

    p = render.plan(utt, head)
    print(f"\nwarm synthesis, head {head.name!r} at {head.size[1]}×{head.size[0]}, {len(p.times)} frames, "
          f"chunks of {render.CHUNK}:")  # fmt: skip
    for mode in render.modes_of(head):
        synth = render.Synthesiser(head, mode=mode)
        next(synth.frames(p))  # compile
        t = time.perf_counter()
        n = sum(1 for _ in synth.frames(p))
        dt = time.perf_counter() - t
        print(f"  {mode:14s} {n / dt:7.1f} frames/s = {n / dt / 25:5.2f}× real time")
    if head.footage is not None:
        footage_speed(head, p)
    # the default render adds the living face: blinks composited, every frame moved by its pose
    if head.idle is not None:
        synth = render.Synthesiser(head)
        anim = living.animate(head.idle, utt.phones, p.times, 25.0, seed=0)
        next(living.apply(synth.frames(p), anim, head.idle, 25.0))  # compile
        t = time.perf_counter()
        n = sum(1 for _ in living.apply(synth.frames(p), anim, head.idle, 25.0))
        dt = time.perf_counter() - t
        print(f"  {synth.mode + ', living':14s} {n / dt:7.1f} frames/s = {n / dt / 25:5.2f}× real time "
              f"(motion and {len(anim.blinks)} blinks)")  # fmt: skip


def footage_speed(head, p, repeats: int = 3) -> None:
    """The ``footage`` mode's frames per second (best of `repeats`), on a background take and on
    the still face, with the takes decoded as it goes (none decoded, no background frame made:
    a sentence's first render) and decoded already (the same sentence again)."""
    from jaxtalk import render

    synth = render.Synthesiser(head, mode="footage")
    for still in (False, True):
        next(synth.frames(p, still=still))  # compile
        rates = {}
        for fresh in (True, False):
            best = 0.0
            for _ in range(repeats):
                if fresh:
                    head.footage._decoded.clear()
                    synth._backs.clear()
                t = time.perf_counter()
                n = sum(1 for _ in synth.frames(p, still=still))
                best = max(best, n / (time.perf_counter() - t))
            rates[fresh] = best
        where = "on the still face " if still else "on a background take"
        print(
            f"  footage, {where}: {rates[True]:6.1f} frames/s = {rates[True] / 25:5.2f}× real time "
            f"decoding as it goes, {rates[False]:6.1f} = {rates[False] / 25:5.2f}× decoded already"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="skip the 10-minute run")
    parser.add_argument("--head", action="append", default=[], metavar="FOLDER",
                        help="another head to time the synthesis of (one built at 512², say)")  # fmt: skip
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp())
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp / "cache"))  # a compilation cache of its own
    command = [sys.executable, "-m", "jaxtalk.render", "--text", TEN_SECONDS, "-o", str(tmp / "ten.mp4")]
    walls = []
    for _ in range(2):
        t = time.perf_counter()
        subprocess.run([*command, "--force", "-q"], check=True, env=env, capture_output=True)
        walls.append(time.perf_counter() - t)
    # a sentence of another length: what every new text costs once the cache is warm
    other = [*command[:4], OTHER_TEN_SECONDS, "-o", str(tmp / "other.mp4")]
    t = time.perf_counter()
    subprocess.run([*other, "--force", "-q"], check=True, env=env, capture_output=True)
    walls.append(time.perf_counter() - t)
    phases, wall, _ = child(TEN_SECONDS, str(tmp / "ten-api.mp4"), env)
    print(f"cold command, {phases['audio_s']:.1f} s of speech ({phases['frames']} frames):")
    print(f"  first run, empty compilation cache {walls[0]:6.2f} s wall")
    print(f"  fresh process, cache warm          {walls[1]:6.2f} s wall")
    print(f"  another sentence, cache warm       {walls[2]:6.2f} s wall")
    print(f"phases of a fresh process (cache warm), {wall:.2f} s wall:")
    for k in ("import", "tts", "load+compile+first chunk", "synthesis+encoding"):
        print(f"  {k:28s} {phases[k]:6.2f} s")
    inside = sum(phases[k] for k in phases if k not in ("audio_s", "frames"))
    print(f"  {'process start + exit':28s} {wall - inside:6.2f} s")

    import warnings

    warnings.filterwarnings("ignore")
    from jaxtalk import speech
    from jaxtalk.head import Head, load_default

    utt = speech.say_text(text_of(20))
    for head in [load_default(), *(Head.load(folder) for folder in args.head)]:
        warm_synthesis(head, utt)

    durations = (60,) if args.quick else (60, 600)
    print("\npeak RSS of a full render to mp4 (fresh process each):")
    for seconds in durations:
        phases, wall, rss = child(text_of(seconds), str(tmp / f"{seconds}.mp4"))
        print(f"  {phases['audio_s'] / 60:5.1f} min of speech: peak RSS {rss:7.0f} MiB, wall {wall:6.1f} s")


if __name__ == "__main__":
    main()
