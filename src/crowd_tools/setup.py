from setuptools import find_packages, setup

PACKAGE = "crowd_tools"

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
        "Tooling above the graph: the run orchestrator, evaluation from bags, the paper's "
        "experiments, their metrics and figures, and the learning pipeline's training set "
        "and calibration."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "crowd_run = crowd_tools.orchestrate:main",
        ],
    },
)
