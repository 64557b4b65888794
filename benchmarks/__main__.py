"""``python -m benchmarks``: the whole benchmark in one run (see `benchmarks.suite`: one module per stage).

    python -m benchmarks                  # 1,000 and 10,000 frames, both XLA fusion settings,
                                          # the walking example as the user runs it (~8 min)
    python -m benchmarks --quick          # 1,000 frames, default XLA flags (~5 min)
    python -m benchmarks --osim subject01_simbody.osim   # also run OpenSim's IK and ID tools

Writes ``results.json`` and ``results.md`` to ``--out`` (default: this folder).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
from pathlib import Path  # noqa: E402

from .suite import child_main, run  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1,000 frames, default XLA flags, fewer repeats")
    parser.add_argument("--frames", type=int, nargs="+", help="trial lengths (default 1000 10000; quick: 1000)")
    parser.add_argument("--numpy-frames", type=int, help="frames the NumPy baseline is timed on (default 200)")
    parser.add_argument(
        "--repeats", type=int, help="timed calls per measurement (default 5, at most 3 above 1,000 frames; quick: 3)"
    )
    parser.add_argument("--osim", help="a Gait2354 .osim model for OpenSim's IK and ID tools")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent, help="folder for results.json/.md")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--child-out", help=argparse.SUPPRESS)
    parser.add_argument("--child-args", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child_main(args.child, args.child_out, args.child_args)
        return
    frames = args.frames or ([1000] if args.quick else [1000, 10000])
    numpy_frames = args.numpy_frames if args.numpy_frames is not None else (50 if args.quick else 200)
    repeats = args.repeats or (3 if args.quick else 5)
    run(args.quick, frames, numpy_frames, repeats, args.osim, args.out)


if __name__ == "__main__":
    main()
