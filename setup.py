"""ament_python packaging for aerial_manipulator (colcon build / ros2 run, or pip)."""
import os
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'aerial_manipulator'

# Every executable of DESIGN.md's node graph, plus the tools. colcon installs
# them to lib/aerial_manipulator/ (see setup.cfg), which is what `ros2 run` execs.
EXECUTABLES = {
    'mocap_node': 'nodes.mocap_node',
    'accel_estimator_node': 'nodes.accel_estimator_node',
    'feedforward_node': 'nodes.feedforward_node',
    'l1_node': 'nodes.l1_node',
    'sim_node': 'nodes.sim_node',
    'bridge_node': 'nodes.bridge_node',
    'virtual_crazyflie': 'nodes.virtual_crazyflie_node',
    'composed': 'nodes.composed',
    'bag_record': 'bag.record_cli',
    'bag_play': 'bag.play_cli',
    'bag_rerun': 'bag.rerun_cli',
    'bag_figures': 'tools.bag_figures',
    'flight': 'tools.main_job',
    'reproduce': 'tools.reproduce',
    'design': 'tools.design_cli',
    'batch_flights': 'tools.batch_flights',
    'mocap_source': 'nodes.mocap_source_node',
    'am_param': 'tools.am_param',
    'live_view': 'tools.live_view',
    'preflight': 'tools.preflight',
}

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    # C compiled into the SITL firmware build (crazyflie.sitl_build)
    package_data={PACKAGE: ['crazyflie/sitl_app/*.c', 'crazyflie/sitl_app/*.h']},
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config', glob('config/*.yaml')),
        # the vehicle app's sources: firmware_impl c builds its law from them when installed
        *((f'share/{PACKAGE}/{d}',
           [f for f in glob(f'{d}/*') if os.path.isfile(f) and not f.endswith('.o')])
          for d in ('firmware', 'firmware/src/law', 'firmware/src/app', 'firmware/host',
                    'firmware/tools')),
        (f'share/{PACKAGE}/urdf', glob('urdf/*.urdf')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='aerial_manipulator developers',
    maintainer_email='aerial-manipulator@example.org',
    description='Flight control, estimation, simulation and tools for a Crazyflie-based '
                'quadrotor with a 2-link servo arm (ROS 2 Jazzy).',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [f'{exe} = {PACKAGE}.{mod}:main' for exe, mod in EXECUTABLES.items()],
    },
)
