from glob import glob

from setuptools import find_packages, setup

PACKAGE = "crowd_study"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "tests", "tests.*"]),
    package_data={PACKAGE: ["py.typed", "web/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/web", sorted(glob("crowd_study/web/*"))),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Crowd Personality Team",
    maintainer_email="dev@crowd-personality.org",
    description="The user study: browser game, session recording, bots and the study statistics.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "game_node = crowd_study.game_node:main",
            "game = crowd_study.play:main",
            "study = crowd_study.study:main",
        ],
    },
)
