"""The Python API's cost per sentence in one process: ``python benchmarks/api.py [--repeats N]``.

Prints, in one run:

1. a first ``jaxtalk.say`` (it loads the head and compiles the programs);
2. a second ``say`` of another sentence of the same length;
3. the same sentence rendered through a synthesiser kept from before, step by step (TTS, plan,
   synthesis, the living face): what a caller who manages their own `Synthesiser` pays.

and the ratio of (2) to (3); the medians of `--repeats` runs of each. The process's one cache of
heads and compiled programs (`jaxtalk.render.load_head`, `synthesiser`) is what makes (2) cost what (3) does.

Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import statistics
import time

FIRST = "Bob bought purple marbles at the market."
SECOND = "Sue sold yellow pebbles near the harbour."  # the same length, within a frame or two


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5, help="runs of (2) and (3), their median printed")
    args = ap.parse_args()

    started = time.perf_counter()
    import numpy as np

    import jaxtalk
    from jaxtalk import living, speech
    from jaxtalk.render import load_head, plan, synthesiser

    imported = time.perf_counter() - started

    def timed(f):
        t = time.perf_counter()
        out = f()
        return time.perf_counter() - t, out

    first, r1 = timed(lambda: jaxtalk.say(FIRST))
    seconds, frames = [], 0
    for _ in range(args.repeats):
        t, r2 = timed(lambda: jaxtalk.say(SECOND))
        seconds.append(t)
        frames = len(r2.frames)
    head = load_head()
    synth = synthesiser(head, "samples")

    def reused():
        utt = speech.say_text(SECOND)
        p = plan(utt, head)
        made, _ = living.living_frames(synth.frames(p), head.idle, utt.phones, p.times, 25.0)
        return np.stack(list(made))

    reuse = [timed(reused)[0] for _ in range(args.repeats)]
    second, again = statistics.median(seconds), statistics.median(reuse)
    print(f"imports: {imported:.2f} s")
    print("| call | frames | time (s) |\n|---|---:|---:|")
    print(f"| first `say` | {len(r1.frames)} | {first:.2f} |")
    print(f"| second `say`, another sentence (median of {args.repeats}) | {frames} | {second:.3f} |")
    print(f"| the same sentence, a reused synthesiser (median of {args.repeats}) | {frames} | {again:.3f} |")
    print(f"second say / reused synthesiser: {second / again:.2f}x")


if __name__ == "__main__":
    main()
