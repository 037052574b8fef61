from glob import glob

from setuptools import find_packages, setup

package_name = 'chordata_driver'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='dkmpc developers',
    maintainer_email='dkmpc@example.org',
    description='Drivers of the real Chordata arm: the MicronTracker tracker node and the nine-channel valve driver.',
    license='Apache-2.0',
    entry_points={
        # Executables are registered here by the issue that delivers them (never as stubs).
        'console_scripts': [
            'tracker = chordata_driver.tracker_node:main',
            'valves = chordata_driver.valves_node:main',
            'calibrate = chordata_driver.calibrate_node:main',
            'check = chordata_driver.check_node:main',
        ],
    },
)
