"""ament_python build of ppsr_ros (colcon build; pip install -e . in the project's venv)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'ppsr_ros'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=['ppsr_ros', 'ppsr_ros.*', 'sim_nodes', 'sim_nodes.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config', sorted(glob('config/*.yaml'))),  # a parameter file per node
        (f'share/{PACKAGE}/config/viz', sorted(glob('config/viz/*'))),  # rviz2 config and Foxglove layout
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='ppsr_ros maintainers',
    maintainer_email='ppsr-ros@example.com',
    description='P-PSR: learning predictive state representations for planning, on ROS 2.',
    license='Apache-2.0',
    python_requires='>=3.10',
    entry_points={
        'console_scripts': [
            'room_sim = sim_nodes.room_node:main',
            'pen_sim = sim_nodes.pen_node:main',
            'explorer = sim_nodes.explorer_node:main',
            'recorder = ppsr_ros.recorder_node:main',
            'belief_runtime = ppsr_ros.runtime_node:main',
            'ppsr = ppsr_ros.cli:main',
        ],
    },
)
