from glob import glob

from setuptools import find_packages, setup

package_name = 'chordata_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='dkmpc developers',
    maintainer_email='dkmpc@example.org',
    description='A physically grounded simulator of the Chordata soft arm that stands in for its hardware.',
    license='Apache-2.0',
    entry_points={
        # Executables are registered here by the issue that delivers them (never as stubs).
        'console_scripts': [
            'sim = chordata_sim.sim_node:main',
        ],
    },
)
