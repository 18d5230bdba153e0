"""Test order for ``pytest -n auto --dist loadfile`` (README, .ci/run).

Each test file goes to one worker, in collection order. The files whose every test is slow
(``pytestmark = pytest.mark.slow``: minutes of eigen-solves on real shapes) go first: in
alphabetical order test_operator_accuracy.py started 205 s into a 2-worker run and finished
alone at 430 s, the other worker idle since 273 s; and xdist's own reordering (files with the
most tests first, which puts these few long tests last) is turned off.
"""
from __future__ import annotations


def _all_slow(module) -> bool:
    marks = getattr(module, "pytestmark", [])
    marks = marks if isinstance(marks, list) else [marks]
    return any(getattr(m, "name", None) == "slow" for m in marks)


def pytest_configure(config):
    if hasattr(config.option, "loadscopereorder"):  # xdist >= 3.8 (pyproject asks for it)
        config.option.loadscopereorder = False


def pytest_collection_modifyitems(session, config, items):
    items.sort(key=lambda item: not _all_slow(getattr(item, "module", None)))  # doctests: none  # stable: files keep their order
