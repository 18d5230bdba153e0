"""Warnings point at the user's line, however many pcshape functions lie between.

A fixed ``stacklevel`` is right for one call path only: the heat walk's "one accumulator
region" warning, reached through ``segment(method="heatwalk")``, was shown at
``pcshape/segmentation/pipeline.py:344``, while a direct ``heat_walk`` call showed the user's
line. Every ``warnings.warn`` of the library now takes ``_args.user_stacklevel()``.
"""
from __future__ import annotations

import ast
import pathlib
import warnings

import pcshape
from pcshape import datasets

PACKAGE = pathlib.Path(pcshape.__file__).parent


def test_a_warning_through_segment_points_at_the_callers_line():
    cloud = datasets.sphere(3000).normalized()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        pcshape.segment(cloud, method="heatwalk", k=100, operator="robust")
    said = [w for w in caught if "one accumulator region" in str(w.message)]
    assert said and all(w.filename == __file__ for w in said), \
        [(w.filename, w.lineno) for w in said]


def test_no_library_warning_has_a_fixed_stacklevel():
    # the command line's own warnings are shown by its handler, which ignores the location
    # (and importing _args there would load NumPy before --help)
    fixed = []
    for path in PACKAGE.rglob("*.py"):
        if path.parent.name == "cli" or path.name == "_args.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "warn"
                    and isinstance(getattr(node.func, "value", None), ast.Name)
                    and node.func.value.id == "warnings"):
                for kw in node.keywords:
                    if kw.arg == "stacklevel" and isinstance(kw.value, ast.Constant):
                        fixed.append(f"{path.relative_to(PACKAGE)}:{node.lineno}")
    assert not fixed, fixed
