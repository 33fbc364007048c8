"""Package layout for setuptools; all metadata lives in pyproject.toml.

The robot assets live in the repository's top-level ``assets/`` folder and install as ``vqloco.assets``, so
``vqloco.paths.assets_dir()`` finds them both from a checkout and from an installed wheel.
"""

from setuptools import find_packages, setup

setup(
    packages=find_packages(include=["vqloco", "vqloco.*"]) + ["vqloco.assets"],
    package_dir={"vqloco.assets": "assets"},
)
