"""Make the pictures of docs/tutorial.md by running the tutorial's own commands.

    python docs/make_figures.py                 # every section
    python docs/make_figures.py hks noise       # some sections
    python docs/make_figures.py --list          # the sections and what each needs
    python docs/make_figures.py --dry-run       # only check that the tutorial shows them all

Run from anywhere; commands run in the repository root, exactly as the tutorial prints them
(shell commands through ``pcshape``, Python snippets with ``exec``), writing to build/tutorial/.
The pictures are then copied to docs/img/ as palette PNGs (a few tens of KB each). At the end
every command and snippet is checked to appear verbatim in docs/tutorial.md, so the
tutorial shows exactly what made its pictures.

Needs ``../shared/data`` (the models and the PSB subset). Clouds are kept to <= 10k points and
k <= 100 eigenpairs, so the whole run takes minutes on two cores.
"""
from __future__ import annotations

import argparse
import shlex
import shutil
import subprocess
import sys
import textwrap
import time
import traceback
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
IMG = DOCS / "img"
WORK = ROOT / "build" / "tutorial"
DATA = ROOT.parent / "shared" / "data"
MAX_IMAGE_BYTES = 150_000

SECTIONS: dict[str, Callable[["Run"], None]] = {}
NEEDS: dict[str, str] = {}
#: the sections whose files (under build/tutorial/) a section reads
AFTER: dict[str, tuple[str, ...]] = {}


def section(name: str, needs: str = "", after: tuple[str, ...] = ()):
    def register(fn):
        SECTIONS[name] = fn
        NEEDS[name] = needs
        AFTER[name] = after
        return fn
    return register


def with_prerequisites(asked: list[str]) -> list[str]:
    """``asked`` and the sections they read the files of, in the tutorial's order (``hks``
    alone failed on a fresh tree: it reads the clouds the ``clouds`` section writes)."""
    wanted: set[str] = set()

    def add(name: str) -> None:
        if name not in wanted:
            wanted.add(name)
            for before in AFTER[name]:
                add(before)

    for name in asked:
        add(name)
    return [name for name in SECTIONS if name in wanted]


class Run:
    """Runs one section's commands and snippets, recording them for the check."""

    def __init__(self, dry: bool = False) -> None:
        self.shown: list[str] = []
        self.namespace: dict = {}
        self.dry = dry

    def sh(self, command: str) -> None:
        print(f"$ {command}", flush=True)
        self.shown.append(command)
        if self.dry:
            return
        start = time.perf_counter()
        subprocess.run(shlex.split(command), cwd=ROOT, check=True)
        print(f"  ({time.perf_counter() - start:.1f} s)", flush=True)

    def py(self, code: str) -> None:
        code = textwrap.dedent(code).strip("\n")
        print(textwrap.indent(code, ">>> "), flush=True)
        self.shown.append(code)
        if self.dry:
            return
        start = time.perf_counter()
        import os

        here = os.getcwd()
        os.chdir(ROOT)
        try:
            exec(compile(code, "<tutorial>", "exec"), self.namespace)
        finally:
            os.chdir(here)
        print(f"  ({time.perf_counter() - start:.1f} s)", flush=True)

    def image(self, produced: str, name: str) -> None:
        """Copy build/tutorial/<produced> to docs/img/<name>, as a small palette PNG."""
        from PIL import Image

        if self.dry:
            return
        import numpy as np

        src = ROOT / produced
        IMG.mkdir(parents=True, exist_ok=True)
        dst = IMG / name
        img = Image.open(src).convert("RGB")
        # a 256-colour palette (max-coverage keeps rare colours, e.g. a small segment's) cuts
        # PNG sizes 3-5x; if any pixel would change visibly, keep full colour instead
        small = img.quantize(colors=256, method=Image.Quantize.MAXCOVERAGE, dither=Image.Dither.NONE)
        error = np.abs(np.asarray(img, int) - np.asarray(small.convert("RGB"), int)).sum(axis=2)
        (small if error.max() <= 40 else img).save(dst, optimize=True)
        size = dst.stat().st_size
        if size > MAX_IMAGE_BYTES:
            raise RuntimeError(f"docs/img/{name} is {size / 1000:.0f} KB; make the figure smaller")
        print(f"  -> docs/img/{name} ({size / 1000:.0f} KB)", flush=True)


# ------------------------------------------------------------------------ sections
@section("clouds", "the models in ../shared/data/models")
def clouds(r: Run) -> None:
    r.py("""
        import pcshape
        for name in ("camel_b.obj", "armadillo.obj"):
            sample = pcshape.sample_mesh(f"../shared/data/models/{name}", 8000, seed=0)
            sample.cloud.write(f"build/tutorial/{name.split('.')[0]}.ply")
        pcshape.read("../shared/data/models/fandisk.off").write("build/tutorial/fandisk.ply")
    """)


@section("hks", "pcshape hks", after=("clouds",))
def hks(r: Run) -> None:
    r.sh("pcshape hks build/tutorial/camel_b.ply -k 100 -t 0.005 0.02 0.1 "
         "-o build/tutorial/camel-hks.ply --save-eig build/tutorial/camel-eig.npz")
    r.sh("pcshape hks build/tutorial/armadillo.ply -k 100 -t 0.005 0.02 0.1 "
         "-o build/tutorial/armadillo-hks.ply --save-eig build/tutorial/armadillo-eig.npz")
    r.py("""
        from pcshape import plot, read
        for name, view in (("camel", (15, 60)), ("armadillo", (10, 20))):
            c = read(f"build/tutorial/{name}-hks.ply")
            panels = [(c, f, f.replace("hks_t", "HKS, t = ")) for f in c.fields if f.startswith("hks_t")]
            plot.plot_panels(panels, view=view, clip=1, path=f"build/tutorial/{name}-hks.png")
    """)
    r.image("build/tutorial/camel-hks.png", "camel-hks.png")
    r.image("build/tutorial/armadillo-hks.png", "armadillo-hks.png")


@section("noise", "pcshape hks, PointCloud.with_noise", after=("clouds",))
def noise(r: Run) -> None:
    r.py("""
        import pcshape
        camel = pcshape.read("build/tutorial/camel_b.ply")
        for p in (0.5, 1.0):
            camel.with_noise(p, seed=0).write(f"build/tutorial/camel-p{p}.ply")
    """)
    r.sh("pcshape hks build/tutorial/camel-p0.5.ply -k 100 -t 0.02 -o build/tutorial/camel-p0.5-hks.ply")
    r.sh("pcshape hks build/tutorial/camel-p1.0.ply -k 100 -t 0.02 -o build/tutorial/camel-p1.0-hks.ply")
    r.py("""
        from pcshape import plot, read
        panels = [(read(f"build/tutorial/camel{s}-hks.ply"), "hks_t0.02", title)
                  for s, title in (("", "clean"), ("-p0.5", "noise p = 0.5"), ("-p1.0", "noise p = 1.0"))]
        plot.plot_panels(panels, view=(15, 60), path="build/tutorial/camel-noise.png")
        import numpy as np
        clean = panels[0][0].fields["hks_t0.02"]
        for cloud, field, title in panels:
            f = cloud.fields[field]
            print(f"{title}: median {np.median(f):.2f}, 99th percentile {np.percentile(f, 99):.1f}, "
                  f"correlation with clean {np.corrcoef(f, clean)[0, 1]:.3f}")
    """)
    r.image("build/tutorial/camel-noise.png", "camel-noise.png")


@section("segment", "persistence_segmentation", after=("hks",))
def segment(r: Run) -> None:
    r.py("""
        import pcshape
        from pcshape import plot
        camel = pcshape.read("build/tutorial/camel_b.ply")
        op = pcshape.laplacian(camel.normalized())           # as pcshape hks did
        eig = pcshape.Eigensystem.load("build/tutorial/camel-eig.npz")
        f = pcshape.hks(eig, 0.02)
        seg = pcshape.persistence_segmentation(op, f, n_segments=7)
        print(seg.n_segments, f"segments, tau = {seg.params['tau']:.4f}", "sizes", seg.sizes)
        plot.plot_cloud(camel, seg.labels, views=((15, 60), (15, 240)), label="segment",
                        path="build/tutorial/camel-segments.png")
        plot.plot_persistence_diagram(seg.diagram, tau=seg.params["tau"],
                                      path="build/tutorial/camel-diagram.png")
        plot.plot_spectrum(eig, path="build/tutorial/camel-spectrum.png")
    """)
    r.image("build/tutorial/camel-segments.png", "camel-segments.png")
    r.image("build/tutorial/camel-diagram.png", "camel-diagram.png")
    r.image("build/tutorial/camel-spectrum.png", "camel-spectrum.png")


@section("types", "persistence_segmentation, group_segments")
def types(r: Run) -> None:
    r.py("""
        import pcshape
        from pcshape import datasets, plot
        spheres = datasets.fused_spheres(n=6000, seed=0).with_noise(0.125, seed=0)
        op = pcshape.laplacian(spheres.normalized())
        eig = pcshape.eigensystem(op, 100)
        f = pcshape.hks(eig, 0.01 / eig.values[1])
        seg = pcshape.persistence_segmentation(op, f, n_segments=8)  # the paper's eight
        types = pcshape.group_segments(seg)                  # n_types: the balance's minimum
        print(seg.n_segments, "segments ->", types.n_types, "types")
        plot.plot_panels([(spheres, f, "HKS"), (spheres, seg.labels, f"{seg.n_segments} segments"),
                          (spheres, types.point_types, f"{types.n_types} types")],
                         view=(20, 90), up="z", path="build/tutorial/spheres-types.png")
        plot.plot_balance(types, path="build/tutorial/spheres-balance.png")
    """)
    r.image("build/tutorial/spheres-types.png", "spheres-types.png")
    r.image("build/tutorial/spheres-balance.png", "spheres-balance.png")


@section("types_t", "persistence_segmentation, group_segments (the measurement behind section 4's t)")
def types_t(r: Run) -> None:
    r.py("""
        import numpy as np
        import pcshape
        from pcshape import datasets
        spheres = datasets.fused_spheres(n=6000, seed=0).with_noise(0.125, seed=0)
        part, kind = spheres.fields["part"], spheres.fields["kind"]
        op = pcshape.laplacian(spheres.normalized())
        eig = pcshape.eigensystem(op, 100)
        print("| t·λ_1 | asked | segments | purity | types | big/small agreement |")
        print("|---|---|---|---|---|---|")
        for factor in (0.005, 0.01, 0.02, 0.05, 0.1):
            f = pcshape.hks(eig, factor / eig.values[1])
            for asked in ("auto", 8):
                seg = pcshape.persistence_segmentation(op, f, **({} if asked == "auto" else {"n_segments": 8}))
                types = pcshape.group_segments(seg)
                major = np.array([np.bincount(part[seg.labels == s]).argmax() for s in range(seg.n_segments)])
                purity = (major[seg.labels] == part).mean()  # points whose segment is mostly their sphere
                agree = (max((types.point_types == kind).mean(), (types.point_types == 1 - kind).mean())
                         if types.n_types == 2 else float("nan"))
                print(f"| {factor} | {asked} | {seg.n_segments} | {purity:.2f} | {types.n_types} | {agree:.2f} |")
    """)


@section("heatwalk", "heat_walk", after=("hks",))
def heatwalk(r: Run) -> None:
    r.py("""
        import pcshape
        from pcshape import plot
        arm = pcshape.read("build/tutorial/armadillo.ply")
        eig = pcshape.Eigensystem.load("build/tutorial/armadillo-eig.npz")
        paper = pcshape.heat_walk(eig, 0.1, merge=0)  # the walk alone (steps 1-8, with tol)
        walk = pcshape.heat_walk(eig, 0.1)            # default: plateau merge afterwards
        for w in (paper, walk):
            print(w.n_segments, "regions (the last one the dissipator)", w.sizes)
        plot.plot_panels([(arm, pcshape.hks(eig, 0.1), "HKS, t = 0.1"),
                          (arm, paper.labels, f"walk only: {paper.n_segments} regions"),
                          (arm, walk.labels, f"with plateau merge: {walk.n_segments}")],
                         view=(10, 20), path="build/tutorial/armadillo-heatwalk.png")
    """)
    r.image("build/tutorial/armadillo-heatwalk.png", "armadillo-heatwalk.png")


@section("edges", "pcshape edges, pcshape segment --method curvature", after=("clouds",))
def edges(r: Run) -> None:
    r.sh("pcshape edges build/tutorial/fandisk.ply -o build/tutorial/fandisk-edges.ply")
    r.sh("pcshape segment build/tutorial/fandisk.ply --method curvature -o build/tutorial/fandisk-curv")
    r.sh("pcshape segment build/tutorial/fandisk.ply --segments 17 -k 100 -o build/tutorial/fandisk-hks")
    r.py("""
        import numpy as np
        from pcshape import plot, read
        fandisk = read("build/tutorial/fandisk-edges.ply")  # coloured: edges red, the rest grey
        curv = np.loadtxt("build/tutorial/fandisk-curv/labels.txt", dtype=int)
        hks = np.loadtxt("build/tutorial/fandisk-hks/labels.txt", dtype=int)
        plot.plot_panels([(fandisk, fandisk.colors, "sharp edges"),
                          (fandisk, hks, f"HKS only: {hks.max() + 1} segments"),
                          (fandisk, curv, f"with curvature: {curv.max() + 1} segments")],
                         view=(25, 215), path="build/tutorial/fandisk.png")
    """)
    r.image("build/tutorial/fandisk.png", "fandisk.png")


@section("retrieval", "pcshape index / query, pcshape.similarity")
def retrieval(r: Run) -> None:
    r.py("""
        import os
        os.makedirs("build/tutorial/psb", exist_ok=True)
        # four of each: Human 1-4, Cup 21-24, Airplane 61-64, Ant 81-84; cup 25 is the query
        for i in [*range(1, 5), *range(21, 25), *range(61, 65), *range(81, 85)]:
            if not os.path.exists(f"build/tutorial/psb/{i}.off"):
                os.symlink(os.path.abspath(f"../shared/data/psb/off/{i}.off"), f"build/tutorial/psb/{i}.off")
    """)
    r.sh("pcshape index build/tutorial/psb -o build/tutorial/psb.npz -k 100 --mesh-samples 2000 --jobs 0")
    r.sh("pcshape query ../shared/data/psb/off/25.off --db build/tutorial/psb.npz --top 5")
    r.py("""
        import os
        from pcshape import plot
        from pcshape.similarity import ShapeIndex
        from pcshape.similarity.pipeline import describe, load_shape
        index = ShapeIndex.load("build/tutorial/psb.npz")
        result = index.query(describe("../shared/data/psb/off/25.off", index.build), top=5)
        shape = lambda path: load_shape(path, mesh_points="area", mesh_samples=2000, seed=0)
        matches = [(name, shape(f"build/tutorial/psb/{os.path.basename(name)}"), d)
                   for name, d, _ in result]
        plot.plot_retrieval(shape("../shared/data/psb/off/25.off"), matches, query_name="cup 25",
                            path="build/tutorial/query-25.png")
    """)
    r.image("build/tutorial/query-25.png", "query-25.png")


@section("cli", "pcshape segment --png", after=("clouds",))
def cli(r: Run) -> None:
    r.sh("pcshape segment build/tutorial/camel_b.ply --segments 7 -t 0.02 -k 100 "
         "-o build/tutorial/camel-seg --png build/tutorial/camel-seg.png")
    r.image("build/tutorial/camel-seg.png", "camel-seg-cli.png")


@section("viewer", "pcshape view (and Chromium, for the screenshot)", after=("hks",))
def viewer(r: Run) -> None:
    r.sh("pcshape view build/tutorial/armadillo-hks.ply -o build/tutorial/armadillo.html")
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        print("  (no Chromium: no screenshot of the viewer)")
        return
    out = WORK / "viewer-screenshot.png"
    profile = WORK / "chromium-profile"
    url = (WORK / "armadillo.html").as_uri() + "#field=hks_t0.02"
    subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                    "--no-first-run", "--disable-background-networking",
                    "--disable-component-update", "--disable-sync", "--enable-unsafe-swiftshader",
                    "--hide-scrollbars", f"--user-data-dir={profile}", "--window-size=900,620",
                    f"--screenshot={out}", url], check=True, capture_output=True, timeout=120)
    r.image(str(out.relative_to(ROOT)), "viewer.png")


# ------------------------------------------------------------------------ main
def check_doc(shown: list[str]) -> list[str]:
    """The commands and snippets that docs/tutorial.md does not show verbatim."""
    text = (DOCS / "tutorial.md").read_text(encoding="utf-8") if (DOCS / "tutorial.md").exists() else ""
    return [s for s in shown if s not in text]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sections", nargs="*", help=f"sections to run (default all: {' '.join(SECTIONS)})")
    parser.add_argument("--list", action="store_true", help="list the sections and exit")
    parser.add_argument("--dry-run", action="store_true",
                        help="run nothing; only check that docs/tutorial.md shows every command")
    args = parser.parse_args(argv)
    if args.list:
        for name, needs in NEEDS.items():
            first = f" (runs {', '.join(AFTER[name])} first)" if AFTER[name] else ""
            print(f"{name:10s} needs {needs}{first}")
        return 0
    if not DATA.is_dir() and not args.dry_run:
        print(f"make_figures: {DATA} is missing (the shared data)", file=sys.stderr)
        return 2
    unknown = [s for s in args.sections if s not in SECTIONS]
    if unknown:
        parser.error(f"unknown section(s) {' '.join(unknown)}; choose from {' '.join(SECTIONS)}")
    WORK.mkdir(parents=True, exist_ok=True)
    shown: list[str] = []
    failed: list[str] = []
    sections = with_prerequisites(args.sections) if args.sections else list(SECTIONS)
    extra = [name for name in sections if name not in args.sections] if args.sections else []
    if extra:
        print(f"(also running {' '.join(extra)}, whose files the sections asked for read)")
    for name in sections:
        print(f"\n=== {name}", flush=True)
        run = Run(dry=args.dry_run)
        try:
            SECTIONS[name](run)
        except Exception:  # one missing feature must not stop the other pictures
            traceback.print_exc()
            failed.append(name)
        shown += run.shown
    missing = check_doc(shown)
    for s in missing:
        print(f"\nnot in docs/tutorial.md verbatim:\n{s}", file=sys.stderr)
    if failed:
        print(f"\nsections that failed: {' '.join(failed)}", file=sys.stderr)
    return 1 if failed or missing else 0


if __name__ == "__main__":
    sys.exit(main())
