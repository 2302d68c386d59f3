from glob import glob

from setuptools import find_packages, setup

PACKAGE = "personality_estimator"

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
    # The trained behaviour model ships inside the package (estimator.SHIPPED_MODEL).
    package_data={PACKAGE: ["py.typed", "models/*.pt"]},
    data_files=data_files,
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Crowd Personality Team",
    maintainer_email="dev@crowd-personality.org",
    description=(
        "Bayesian estimation of Eysenck PEN personalities from tracked people: the "
        "learned behaviour model, the batched belief filter and its ROS node."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "estimator_node = personality_estimator.estimator_node:main",
            "train = personality_estimator.train:main",
            "replay = personality_estimator.replay:main",
        ],
    },
)
