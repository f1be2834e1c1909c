"""Package layout (the rest of the metadata is in pyproject.toml).

The default parameters live in the repository's top-level ``params/`` (one source) and are installed as the
package ``flightctl.params``, so that an installed flightctl (a wheel, ``pip install .``, pipx) finds them
through ``importlib.resources`` wherever it runs; an editable install maps the same package to ``params/``.
"""

from setuptools import find_packages, setup

setup(
    packages=find_packages(include=["flightctl", "flightctl.*", "sitl", "sitl.*"]) + ["flightctl.params"],
    package_dir={"flightctl.params": "params"},
    package_data={"flightctl": ["py.typed"], "flightctl.params": ["*.yaml", "campaigns/*.yaml", "vehicles/*.yaml"]},
)
