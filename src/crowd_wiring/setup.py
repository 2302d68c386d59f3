from setuptools import find_packages, setup

PACKAGE = "crowd_wiring"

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
        "The wiring every node shares: the graph's topic names and QoS profiles, configs "
        "as described frozen dataclasses, their ROS parameters, and the one main() of "
        "every node."
    ),
    license="Apache-2.0",
)
