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
        "Crowd simulator with ORCA ground-truth personalities, its ROS node, the bag "
        "recorder and the run orchestration."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sim_node = crowd_sim_node.sim_node:main",
            "recorder_node = crowd_sim_node.recorder_node:main",
            "crowd_run = crowd_sim_node.orchestrate:main",
            "replay = crowd_sim_node.replay:main",
            "import_tracks = crowd_sim_node.import_tracks:main",
        ],
    },
)
