from setuptools import find_packages, setup

PACKAGE = "crowd_bags"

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
        "Bags: the pure rosbag2 MCAP library (write, read, recover), the recorder node "
        "and the importer of pedestrian track files."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "recorder_node = crowd_bags.recorder_node:main",
            "import_tracks = crowd_bags.import_tracks:main",
        ],
    },
)
