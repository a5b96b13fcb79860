"""ament_python package fpr_mavlink_bridge. Node executables are listed in ENTRY_POINTS."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "fpr_mavlink_bridge"

# One console script per node, so that `ros2 run <package> <name>` finds lib/<package>/<name>.
ENTRY_POINTS: list[str] = [
    "relay = fpr_mavlink_bridge.relay_node:main",
    "fpr_calibrate_thrust = fpr_mavlink_bridge.calibrate_thrust:main",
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
