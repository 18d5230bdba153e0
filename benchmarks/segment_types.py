"""Clustering the clusters on the ball-and-cube: how many types does ``n_types="auto"`` find?

    python benchmarks/segment_types.py                       # 8000 points, one ball
    python benchmarks/segment_types.py --n 32000 --balls 2   # every corner alike
    python benchmarks/segment_types.py --even                # blue-noise sampling

For each seed, on the clean cloud and on its noisy copy (σ = p·ε, noise seed = seed + 1):
``pcshape.segment`` with its defaults, then ``group_segments(seg, n_types="auto")``. A run is
"ok" when it gives two types, all corners in one and all balls in the other. The corners'
peak HKS values are printed in two groups: the four on a face that carries a ball ("near")
and the rest ("far"). With one ball these are different places at the default t, not one
kind sampled twice. The clustering balance at K = 2 and 3 shows how close the choice was.
Figures and their reading: docs/segmentation.md ("Clustering the clusters").
"""
from __future__ import annotations

import argparse
import sys
import warnings

import numpy as np

import pcshape
from pcshape import datasets

# the outward axis of the face that datasets.ball_and_cube gives ball b (1-based), in order
BALL_AXES = [(0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0), (2, 1.0), (2, -1.0)]


def near_a_ball(point: np.ndarray, balls: int) -> bool:
    """True if the corner nearest ``point`` lies on a face that carries a ball."""
    return any(np.sign(point[axis]) == sign for axis, sign in BALL_AXES[:balls])


def even_ball_and_cube(n: int, seed: int, balls: int, oversample: int = 6) -> pcshape.PointCloud:
    """``datasets.ball_and_cube`` thinned from ``oversample`` × n random points to n even ones
    (farthest-point sampling, the heat walk's exemplar sampler)."""
    from pcshape.segmentation.heatwalk import farthest_point_sample

    dense = datasets.ball_and_cube(oversample * n, seed=seed, balls=balls)
    keep = farthest_point_sample(dense.points, n)
    return pcshape.PointCloud(dense.points[keep], normals=dense.normals[keep],
                              fields={name: v[keep] for name, v in dense.fields.items()})


def fmt(values: np.ndarray) -> str:
    return " ".join(f"{x:.3f}" for x in np.sort(values))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=8000)
    ap.add_argument("--balls", type=int, default=1)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--noise", type=float, default=0.5, help="p of the noisy copies")
    ap.add_argument("--even", action="store_true",
                    help="even (farthest-point) sampling instead of the dataset's random one")
    ap.add_argument("--bandwidth", choices=("global", "local", "auto"), default="global",
                    help="the SPCL's kernel bandwidth (pcshape.spcl)")
    args = ap.parse_args(argv)
    sampling = "even (farthest-point from 6n random)" if args.even else "random"
    print(f"ball_and_cube, {args.n} points, {args.balls} ball(s), {sampling} sampling; "
          f"noisy copies p = {args.noise}; {args.bandwidth} bandwidth")
    print(" seed  noise  segs  types  ok   balance K=2 / K=3   balls          near corners"
          "                  far corners")
    ok_runs = 0
    for seed in range(args.seeds):
        for noisy in (False, True):
            if args.even:
                cloud = even_ball_and_cube(args.n, seed, args.balls)
            else:
                cloud = datasets.ball_and_cube(args.n, seed=seed, balls=args.balls)
            if noisy:
                cloud = cloud.with_noise(args.noise, seed=seed + 1)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                op = pcshape.spcl(cloud, bandwidth=args.bandwidth)
                seg = pcshape.segment(cloud, op=op)
            ty = pcshape.group_segments(seg, n_types="auto")
            part = cloud.fields["part"][seg.peak]
            corner, ball = part == 0, part > 0
            ok = (ty.n_types == 2 and corner.any() and ball.any()
                  and len(set(ty.segment_types[corner])) == 1
                  and len(set(ty.segment_types[ball])) == 1)
            ok_runs += ok
            near = np.array([near_a_ball(p, args.balls) for p in cloud.points[seg.peak]])
            v = seg.peak_value
            balance = ty.balance  # the curve "auto" took its minimum of
            k3 = f"{balance[2]:.4g}" if len(balance) > 2 else "-"
            print(f"{seed:5d}  {'yes' if noisy else 'no':>5s}  {seg.n_segments:4d}  {ty.n_types:5d}  "
                  f"{'ok' if ok else '--':3s}  {balance[1]:.4g} / {k3:9s}  {fmt(v[ball]):13s}  "
                  f"{fmt(v[corner & near]):28s}  {fmt(v[corner & ~near])}", flush=True)
    print(f"two types, corners | balls: {ok_runs} of {2 * args.seeds} runs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
