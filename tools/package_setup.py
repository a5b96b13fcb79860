"""The setup of every ament_python package of this repository. Each package's setup.py names
its console scripts (ENTRY_POINTS, one per executable, so that `ros2 run <package> <name>` finds
lib/<package>/<name>) and calls `setup_package` from its own folder; name, version and
description come from its package.xml.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from glob import glob

from setuptools import find_packages, setup


def setup_package(entry_points: list[str]) -> None:
    """setuptools' setup() of the package in the current folder: its Python packages, the
    ament index marker, package.xml, launch/*.py and config/*.yaml under share/<package>."""
    xml = ET.parse("package.xml").getroot()
    package = xml.findtext("name")
    setup(
        name=package,
        version=xml.findtext("version"),
        packages=find_packages(exclude=["test"]),
        data_files=[
            ("share/ament_index/resource_index/packages", [f"resource/{package}"]),
            (f"share/{package}", ["package.xml"]),
            (f"share/{package}/launch", glob("launch/*.py")),
            (f"share/{package}/config", glob("config/*.yaml")),
        ],
        install_requires=["setuptools"],
        zip_safe=True,
        maintainer="fpr developers",
        maintainer_email="fpr@example.org",
        description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
        license="Apache-2.0",
        entry_points={"console_scripts": entry_points},
    )
