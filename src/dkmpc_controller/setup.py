from glob import glob

from setuptools import find_packages, setup

package_name = 'dkmpc_controller'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.json')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='dkmpc developers',
    maintainer_email='dkmpc@example.org',
    description="The DK-MPC controller node, reference trajectories and the paper's experiments.",
    license='Apache-2.0',
    entry_points={
        # Executables are registered here by the issue that delivers them (never as stubs).
        'console_scripts': [
            'mpc = dkmpc_controller.mpc_node:main',
            'reference = dkmpc_controller.reference_node:main',
            'evaluate = dkmpc_controller.evaluate_cli:main',
            'viz = dkmpc_controller.viz_node:main',
        ],
    },
)
