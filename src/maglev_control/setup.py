"""ament_python package maglev_control; also pip-installable into a plain venv."""
from setuptools import find_packages, setup

PACKAGE = "maglev_control"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="maglev maintainers",
    maintainer_email="maintainers@maglev-project.org",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="BSD-3-Clause",
    entry_points={
        "console_scripts": [
            "sensor = maglev_control.nodes.sensor_node:main",
            "estimator = maglev_control.nodes.estimator_node:main",
            "controller = maglev_control.nodes.controller_node:main",
            "allocator = maglev_control.nodes.allocator_node:main",
            "design = maglev_control.design_cli:main",
        ],
    },
)
