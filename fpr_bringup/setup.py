"""ament_python package fpr_bringup. Node executables are listed in ENTRY_POINTS."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "fpr_bringup"

# One console script per executable, so that `ros2 run <package> <name>` finds
# lib/<package>/<name>. Append new ones here.
ENTRY_POINTS: list[str] = [
    "fpr_record = fpr_bringup.recorder_node:main",
    "fpr_director = fpr_bringup.director_node:main",
    "fpr_fly = fpr_bringup.fly:main",
    "fpr_replay = fpr_bringup.replay_node:main",
    "fpr_report = fpr_bringup.report:main",
    "fpr_rt_exec = fpr_bringup.scheduling:rt_exec_main",
    "fpr_container = fpr_bringup.container:console_main",
]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.py")),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="fpr developers",
    maintainer_email="fpr@example.org",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    entry_points={"console_scripts": ENTRY_POINTS},
)
