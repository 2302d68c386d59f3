from setuptools import find_packages, setup

PACKAGE = "crowd_adapters"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "tests", "tests.*"]),
    package_data={PACKAGE: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Crowd Personality Team",
    maintainer_email="dev@crowd-personality.org",
    description=(
        "Adapters from people trackers (SPENCER, HuNavSim, leg_tracker, people_msgs) to "
        "crowd_msgs/TrackedAgentArray."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "spencer_adapter = crowd_adapters.spencer_node:main",
            "hunav_adapter = crowd_adapters.hunav_node:main",
            "leg_tracker_adapter = crowd_adapters.leg_tracker_node:main",
            "people_adapter = crowd_adapters.people_node:main",
        ],
    },
)
