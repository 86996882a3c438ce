"""The docstring examples of every shipped module run (against shipped code only)."""

from __future__ import annotations

import doctest
import importlib
import importlib.util
import pkgutil

import pytest

import gromp_envs
import gromp_policies

TORCH_PACKAGES = ("gromp_policies.diffusion", "gromp_policies.inhand")


def _modules() -> list[str]:
    names = []
    for pkg in (gromp_envs, gromp_policies):
        names.append(pkg.__name__)
        for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            names.append(info.name)
    return sorted(n for n in names if not n.endswith("__main__"))


@pytest.mark.parametrize("name", _modules())
def test_docstring_examples(name: str):
    if name.startswith(TORCH_PACKAGES) and importlib.util.find_spec("torch") is None:
        pytest.skip("needs torch (the [policies] extra)")
    if name.startswith("gromp_policies.integrations.lerobot") and (
        importlib.util.find_spec("lerobot") is None
    ):
        pytest.skip("needs lerobot (its own environment: make test-lerobot)")
    module = importlib.import_module(name)
    tests = doctest.DocTestFinder(exclude_empty=True).find(module, name)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    for test in tests:
        for example in test.examples:
            assert "tests." not in example.source, (
                f"{test.name}: a docstring example imports the test suite ({example.source!r}); "
                "examples must use shipped code only (gromp_policies.testing has the fake env)"
            )
        runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{result.failed} docstring example(s) of {name} failed"
