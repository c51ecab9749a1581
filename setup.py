"""ament_python build of piezo_ros (colcon build, or pip install for pip-only users)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "piezo_ros"

# ROS nodes: `ros2 run piezo_ros <name>` finds them in lib/piezo_ros.
NODES = {
    "plant_node": "piezo_ros.nodes.plant_node:main",
    "controller_node": "piezo_ros.nodes.controller_node:main",
    "reference_node": "piezo_ros.nodes.reference_node:main",
    "force_observer_node": "piezo_ros.nodes.force_observer_node:main",
    "supervisor_node": "piezo_ros.nodes.supervisor_node:main",
    "recorder_node": "piezo_ros.nodes.recorder_node:main",
    "model_monitor_node": "piezo_ros.nodes.model_monitor_node:main",
    "stage_driver_node": "piezo_ros.nodes.stage_driver_node:main",
    # every node of a bringup in one process (piezo-ros launch --composed)
    "piezo_container": "piezo_ros.nodes.container:main",
}
# Command-line tools.
CLIS = {
    "piezo-ros": "piezo_ros.cli.piezo_ros:main",
    "piezo-bag": "piezo_ros.cli.bag:main",
    "piezo-ident": "piezo_ros.cli.ident:main",
    "piezo-diagnose": "piezo_ros.cli.diagnose:main",
    "piezo-monitor": "piezo_ros.cli.monitor:main",
}

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*"]),
    package_data={PACKAGE: ["py.typed", "data/fsm/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml", "LICENSE", "CHANGELOG.rst"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.py") + glob("launch/*.yaml")),
        (f"share/{PACKAGE}/msg", glob("msg_defs/msg/*.msg")),
        (f"share/{PACKAGE}/srv", glob("msg_defs/srv/*.srv")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="piezo_ros developers",
    maintainer_email="piezo-ros@example.org",
    description="Piezo micro/nano-positioning and micromanipulation for ROS 2 Jazzy",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [f"{k} = {v}" for k, v in {**NODES, **CLIS}.items()],
    },
)
