"""ament_python build of jackknife_ros (the observer) and sim_nodes (the simulator)."""
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup
from setuptools.command.build_py import build_py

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


class BuildPyWithKernelCache(build_py):
    """``build_py`` that also carries numba's on-disk cache of the compiled kernels (``__pycache__/
    *.nbi, *.nbc``, written by ``jackknife warmup``) into the build, so that an install made from a
    warmed tree starts its nodes without compiling (about 1.5 min of CPU on a slow machine).

    numba (0.68, pinned) keys the cache on each kernel's source (a hash of the file's content), its
    bytecode and the CPU, not on the file's path or time: an index that does not match the
    installed file or the machine is ignored and the kernel compiled as without it.
    """

    def run(self) -> None:
        super().run()
        root = Path(__file__).resolve().parent
        for package in self.packages:
            parts = package.split('.')
            cached = sorted(root.joinpath(*parts, '__pycache__').glob('*.nb[ic]'))
            if cached:
                target = Path(self.build_lib, *parts, '__pycache__')
                self.mkpath(str(target))
                for path in cached:
                    self.copy_file(str(path), str(target / path.name))


setup(
    name=PACKAGE,
    cmdclass={'build_py': BuildPyWithKernelCache},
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
