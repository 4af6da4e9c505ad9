"""The doctests of every module of `reconbench.metrics` run in the suite (each metric's known-answer
example, DESIGN.md: Kaolin-style "formula and a doctest"). New metrics modules are found by pkgutil."""

import doctest
import importlib
import pkgutil

import pytest

import reconbench.metrics

MODULES = sorted(m.name for m in pkgutil.iter_modules(reconbench.metrics.__path__, "reconbench.metrics."))


def test_metrics_modules_are_found():
    assert {"reconbench.metrics.voxels", "reconbench.metrics.poses"} <= set(MODULES)


@pytest.mark.parametrize("name", MODULES)
def test_doctests(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{module.__file__}: no doctest; give each metric a known-answer example"
    assert result.failed == 0, f"{name}: {result.failed} of {result.attempted} doctest examples failed (output above)"
