"""ament_python package setup; also a plain pip-installable package without ROS."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "lettuce_harvester"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "benchmarks"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.dbc")),
        (f"share/{PACKAGE}/config/fields", glob("config/fields/*.yaml")),
        (f"share/{PACKAGE}/config/foxglove", glob("config/foxglove/*.json")),
        (f"share/{PACKAGE}/rviz", glob("rviz/*.rviz")),
    ],
    python_requires=">=3.10",
    # Only what ROS's apt packages also provide under the same distribution names, so the
    # console scripts start on a Jazzy machine; the rest are extras (requirements.txt).
    install_requires=["setuptools", "numpy>=1.26", "PyYAML>=6"],
    extras_require={
        "cv": ["opencv-python-headless>=4.6"],
        "can": ["python-can>=4.3", "cantools>=39"],
        "bag": ["rosbags==0.11.9"],
        "plot": ["matplotlib>=3.6"],
        "tune": ["tqdm>=4.60"],
        "test": ["pytest>=7", "hypothesis>=6.80"],
        "dask": ["dask[distributed]>=2023.1"],
    },
    zip_safe=True,
    maintainer="lettuce_harvester maintainers",
    maintainer_email="maintainers@lettuce-harvester.invalid",
    description="Camera-guided discrete MPC for an on-off tracked lettuce harvester",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "lettuce-harvester = lettuce_harvester.tools.cli:main",
            "camera_node = lettuce_harvester.nodes.camera_node:main",
            "mpc_controller = lettuce_harvester.nodes.mpc_node:main",
            "can_bridge = lettuce_harvester.nodes.can_bridge_node:main",
            "sim_vehicle = lettuce_harvester.nodes.sim_vehicle_node:main",
            "can_hub = lettuce_harvester.can.hub:main",
        ],
    },
)
