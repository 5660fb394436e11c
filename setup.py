"""ament_python build of jackknife_ros (the observer) and sim_nodes (the simulator)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'jackknife_ros'

# Node executables, installed to lib/jackknife_ros so that `ros2 run jackknife_ros <exe>` finds them.
NODE_ENTRY_POINTS: list[str] = [
    'ekf_observer = jackknife_ros.nodes.ekf_observer:main',
    'j1939_bridge = jackknife_ros.nodes.j1939_bridge:main',
    'mcap_recorder = jackknife_ros.nodes.mcap_recorder:main',
    'bag_player = jackknife_ros.nodes.bag_player:main',
    'stability_controller = jackknife_ros.nodes.stability_controller:main',
    'truck_plant = sim_nodes.nodes.truck_plant:main',
    'brake_controller = sim_nodes.nodes.brake_controller:main',
]

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=['jackknife_ros', 'jackknife_ros.*', 'sim_nodes', 'sim_nodes.*']),
    package_data={'jackknife_ros': ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config', sorted(glob('config/*.yaml') + glob('config/*.dbc'))),
        (f'share/{PACKAGE}/config/scenarios', sorted(glob('config/scenarios/*.yaml'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='jackknife_ros maintainers',
    maintainer_email='maintainers@jackknife-ros.invalid',
    description='Jackknife warning (hitch-angle EKF) and tractor-semitrailer / air-brake simulator.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': ['jackknife = jackknife_ros.cli:main'] + NODE_ENTRY_POINTS,
    },
)
