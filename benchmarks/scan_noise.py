"""Segmentation of depth scans under model-scale noise, global against "auto" bandwidth.

For each scan of ``shared/data/scans`` named on the command line (default: car6.pcd and
rops_cloud.pcd, whose density spreads 3.45 and 4.66 make "auto" choose the local kernel):
``pcshape.segment`` with its defaults on the unit-box cloud and on two noisy copies
(σ = 0.5 × the cloud's global ε, noise seeds 1 and 2), with ``pcshape.spcl(bandwidth=...)``
global and auto. Prints the segment counts and the Rand index of each noisy copy's labels
against the clean cloud's (docs/operator.md, "Uneven sampling"). About 2 minutes on 2 cores.

    python benchmarks/scan_noise.py [car6.pcd rops_cloud.pcd ...]
"""
from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

import pcshape
from pcshape.evaluate import rand_index_error

SCANS = Path(__file__).resolve().parents[2] / "shared" / "data" / "scans"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scans", nargs="*", default=["car6.pcd", "rops_cloud.pcd"])
    ap.add_argument("--noise", type=float, default=0.5, help="p of the noisy copies")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    print(f"{'scan':16} {'bandwidth':9} {'used':6} {'segments':14} Rand index clean ~ noisy")
    for name in args.scans:
        path = SCANS / name
        if not path.exists():
            # a benchmark fails loudly without its data (../shared/data/README)
            print(f"shared data absent: {path}", file=sys.stderr)
            return 1
        clean = pcshape.read(path).normalized()
        clouds = [clean] + [clean.with_noise(args.noise, seed=s) for s in (1, 2)]
        for bandwidth in ("global", "auto"):
            segs = [pcshape.segment(c, op=pcshape.spcl(c, bandwidth=bandwidth)) for c in clouds]
            used = segs[0].params.get("bandwidth_used", bandwidth)
            agree = [1.0 - rand_index_error(segs[0].labels, s.labels) for s in segs[1:]]
            print(f"{name:16} {bandwidth:9} {used:6} {str([s.n_segments for s in segs]):14} "
                  f"{np.array2string(np.array(agree), precision=3)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
