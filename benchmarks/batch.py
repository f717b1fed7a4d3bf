"""Manifest throughput: ``python benchmarks/batch.py [--rows 100] [--workers 1,2] [--scheduler ADDR]``.

Renders one manifest of GRID-grammar sentences ("bin blue at f two now", fixed seed) to mp4, in a
fresh process each time: in-process (the default path), then on a local Dask cluster of each
``--workers`` size (and on the running cluster at ``--scheduler``, if given). For each it prints:

- wall time (from the manifest read to the last row, a local cluster's start included) and the
  cluster's start alone;
- frames per second over the wall time, and the speed-up over the in-process run;
- the per-row overhead: the worker time that was not spent rendering a row, per row, i.e.
  (wall − start) × workers − Σ render seconds, over the rows. It holds the scheduling, moving the
  rows and results, each worker's first head load and compile, and workers idle at the end.

The compilation cache is warmed first, so every run compiles from JAX's persistent cache as a
user's second run does. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import numpy as np

GRID = [
    ["bin", "lay", "place", "set"],
    ["blue", "green", "red", "white"],
    ["at", "by", "in", "with"],
    list("abcdefghijklmnopqrstuvxyz"),
    ["zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine"],
    ["again", "now", "please", "soon"],
]

CHILD = textwrap.dedent(
    """
    import json, sys, time, warnings
    warnings.filterwarnings("ignore")
    from jaxtalk import render
    render.enable_compilation_cache()
    manifest, where = sys.argv[1], sys.argv[2]
    t0 = time.perf_counter()
    client = None
    if where.startswith("workers="):
        client = render.start_cluster(int(where.split("=")[1]))
    elif where != "in-process":
        client = render.connect(where)
    start = time.perf_counter() - t0
    parallel = len(client.scheduler_info()["workers"]) if client is not None else 1
    summary = render.run_manifest(manifest, client=client)
    wall = time.perf_counter() - t0
    if client is not None:
        cluster = client.cluster
        client.close()
        if cluster is not None:
            cluster.close()
    print(json.dumps({"wall": wall, "start": start, "parallel": parallel, "frames": summary.frames,
                      "render": sum(r.seconds for r in summary.rows), "rows": len(summary.rows),
                      "done": summary.count("done")}))
    """
)


def sentences(n: int, seed: int = 20261216) -> list[str]:
    rng = np.random.default_rng(seed)
    return [" ".join(str(rng.choice(words)) for words in GRID).capitalize() + "." for _ in range(n)]


def run(manifest: Path, where: str) -> dict:
    proc = subprocess.run([sys.executable, "-c", CHILD, str(manifest), where], capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{where}: {proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=100, help="sentences in the manifest (default 100)")
    parser.add_argument("--workers", default="1,2", help="local cluster sizes, comma-separated (default 1,2)")
    parser.add_argument("--scheduler", help="also run on the cluster at this address (a shared filesystem)")
    parser.add_argument("--out", help="folder for the videos (default: a temporary one)")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory(dir=args.out) as tmp:
        root = Path(tmp)
        warm = root / "warm.csv"
        with warm.open("w", newline="") as f:
            csv.writer(f).writerows([["text", "out"], ["Bin blue at f two now.", str(root / "warm.mp4")]])
        run(warm, "in-process")

        places = ["in-process"] + [f"workers={n}" for n in args.workers.split(",") if n.strip()]
        places += [args.scheduler] if args.scheduler else []
        texts = sentences(args.rows)
        print(f"{args.rows} GRID sentences, {os.cpu_count()} cores")
        print(f"{'where':>14} {'wall s':>8} {'start s':>8} {'frames':>7} {'frames/s':>9} {'speed-up':>9} "
              f"{'overhead/row ms':>16}")  # fmt: skip
        base = None
        for where in places:
            folder = root / where.replace("/", "_").replace(":", "_").replace("=", "_")
            folder.mkdir()
            manifest = folder / "jobs.csv"
            with manifest.open("w", newline="") as f:
                writer = csv.writer(f)
                writer.writerow(["text", "out"])
                writer.writerows([t, str(folder / f"{k:03d}.mp4")] for k, t in enumerate(texts))
            r = run(manifest, where)
            if r["done"] != args.rows:
                raise SystemExit(f"{where}: only {r['done']} of {args.rows} rows were rendered")
            rate = r["frames"] / r["wall"]
            base = base or rate
            overhead = ((r["wall"] - r["start"]) * r["parallel"] - r["render"]) / r["rows"]
            print(f"{where:>14} {r['wall']:8.1f} {r['start']:8.1f} {r['frames']:7d} {rate:9.1f} "
                  f"{rate / base:8.2f}× {1000 * overhead:16.0f}")  # fmt: skip


if __name__ == "__main__":
    main()
