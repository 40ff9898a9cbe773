"""ament_python package maglev_bringup; also pip-installable into a plain venv."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "maglev_bringup"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["config/*.yaml", "config/*.xml", "config/*.json", "scenarios/*.yaml", "sweeps/*.yaml"]},
    include_package_data=True,
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config",
         sorted(glob(PACKAGE + "/config/*.yaml") + glob(PACKAGE + "/config/*.xml") + glob(PACKAGE + "/config/*.json"))),
        ("share/" + PACKAGE + "/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="maglev maintainers",
    maintainer_email="maintainers@maglev-project.org",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="BSD-3-Clause",
    entry_points={
        "console_scripts": [
            "maglev = maglev_bringup.cli:main",
            "recorder = maglev_bringup.graph.recorder:main",
            "experiment = maglev_bringup.cli.ros_experiment:main",
            "maglev_container = maglev_bringup.graph.container:main",
        ],
    },
)
