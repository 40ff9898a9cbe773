"""ament_python package maglev_common; also pip-installable into a plain venv."""
from setuptools import find_packages, setup

PACKAGE = "maglev_common"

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
    entry_points={"maglev.kernels": ["maglev_common = maglev_common"]},
)
