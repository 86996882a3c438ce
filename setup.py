"""Package list for setuptools (the metadata lives in setup.cfg).

The repository's ``benchmarks/`` folder ships as ``gromp_benchmarks`` (a project-prefixed name,
so an installed wheel never shadows a user's own ``benchmarks`` package); inside the
repository it stays importable as ``benchmarks`` (``python -m benchmarks.sweep``). Its modules
import each other relatively, so both names work.
"""

from setuptools import find_namespace_packages, setup

packages = find_namespace_packages(
    include=["gromp_envs*", "gromp_policies*"], exclude=["*.__pycache__"]
)
setup(
    packages=[*packages, "gromp_benchmarks"],
    package_dir={"gromp_benchmarks": "benchmarks"},
)
