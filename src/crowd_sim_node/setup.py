from glob import glob

from setuptools import find_packages, setup

PACKAGE = "crowd_sim_node"

data_files = [
    ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
    (f"share/{PACKAGE}", ["package.xml"]),
]
config_files = sorted(glob("config/*.yaml"))
if config_files:
    data_files.append((f"share/{PACKAGE}/config", config_files))

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "tests", "tests.*"]),
    package_data={PACKAGE: ["py.typed"]},
    data_files=data_files,
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Crowd Personality Team",
    maintainer_email="dev@crowd-personality.org",
    description=(
        "Crowd simulator: ORCA humans with ground-truth personalities, the robot's "
        "motion, and its ROS node."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sim_node = crowd_sim_node.sim_node:main",
        ],
    },
)
