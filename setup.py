"""The one packaging rule pyproject.toml cannot state: the top-level ``scenarios/`` and
``networks/`` folders ship inside the wheel as the data packages ``sumo_grid.scenarios`` and
``sumo_grid.networks`` (a package-dir mapping, which ``[tool.setuptools.packages.find]`` does
not combine with). Everything else about the package is in pyproject.toml.
"""

from setuptools import find_namespace_packages, setup

DATA_PACKAGES = {"sumo_grid.scenarios": "scenarios", "sumo_grid.networks": "networks"}

setup(
    # Namespace discovery also lists the folders that hold only YAML (conf/budget, conf/grid).
    packages=[*find_namespace_packages(include=["sumo_grid", "sumo_grid.*"],
                                       exclude=["*.__pycache__"]), *DATA_PACKAGES],
    package_dir=DATA_PACKAGES,
    package_data={
        "sumo_grid": ["conf/**/*.yaml", "scenario/*.xsd"],
        # The authored plain XML (nod/edg/con, netccfg) ships with the built networks and
        # routes, so a network can be rebuilt from an install.
        **{name: ["*.xml", "*.netccfg"] for name in DATA_PACKAGES},
    },
)
