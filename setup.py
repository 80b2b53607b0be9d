from glob import glob

from setuptools import find_packages, setup

package_name = "promp_predictor_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*")),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools", "numpy", "scipy", "pyyaml"],
    extras_require={"compiled": ["numba"]},
    zip_safe=True,
    maintainer="promp_predictor_ros developers",
    maintainer_email="promp-predictor-ros@users.noreply.github.com",
    description="Online prediction of movements with a library of ProMPs (Oikonomou et al., ICDL 2024)",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "promp-predictor = promp_predictor_ros.cli:main",
            "predictor_node = promp_predictor_ros.node_command:main",
            "promp-predictor-node = promp_predictor_ros.node_command:main",
        ],
    },
)
