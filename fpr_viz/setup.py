"""ament_python package fpr_viz. Node executables are listed in ENTRY_POINTS."""

from setuptools import find_packages, setup

PACKAGE = "fpr_viz"

# One console script per executable (`ros2 run fpr_viz <name>`).
ENTRY_POINTS: list[str] = [
    "fpr_viz = fpr_viz.viz_node:main",
    "fpr_video = fpr_viz.video:main",
]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="fpr developers",
    maintainer_email="fpr@example.org",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    entry_points={"console_scripts": ENTRY_POINTS},
)
