from glob import glob

from setuptools import find_packages, setup

PACKAGE = "active_planner"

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
        "Robot controllers: a waypoint patrol and the active planner that moves to reduce "
        "the uncertainty of personality beliefs."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "patrol_node = active_planner.patrol_node:main",
            "planner_node = active_planner.planner_node:main",
        ],
    },
)
