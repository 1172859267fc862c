from glob import glob

from setuptools import find_packages, setup

package_name = "wfs_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=["wfs_ros", "wfs_ros.*"]),
    package_data={"wfs_ros": ["data/*", "data/**/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
    ],
    # Runtime dependencies from PyPI (pins: requirements.txt).  rclpy and the message packages come
    # from ROS (package.xml), or from the ros-jazzy-* wheels in a pip-only venv.
    install_requires=[
        "setuptools",
        "numpy",
        "scipy",
        "mujoco",
        "myo-sim",
        "highspy",
        "osqp",
        "numba",
        "rerun-sdk",
        "PyYAML",
        "tqdm",
        "rosbags",
        "matplotlib",
        "threadpoolctl",
        # wfs atlas: distributed engine ([client]: ray://HOST:PORT); parquet (atlas, wfs bag export)
        "ray[client]",
        "pyarrow",
    ],
    extras_require={"opensim": ["opensim"]},  # the OpenSim backend (PATH.osim models)
    zip_safe=True,
    maintainer="wfs_ros developers",
    maintainer_email="wfs_ros@example.org",
    description="Upper-limb Wrench Feasible Set with glenohumeral constraints for ROS 2",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "wfs = wfs_ros.apps.cli:main",
            "wfs_node = wfs_ros.ros.node:main",
            "wfs_managed_node = wfs_ros.ros.managed:main",
            "wfs_record = wfs_ros.apps.playback.recorder:main",
            "wfs_play = wfs_ros.apps.playback.player:main",
            "wfs_demo = wfs_ros.apps.demo:main",
            "wfs_assist = wfs_ros.apps.assist:main",
            "wfs_arm_pose = wfs_ros.ros.arm_pose:main",
        ],
    },
)
