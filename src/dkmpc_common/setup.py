from setuptools import find_packages, setup

package_name = 'dkmpc_common'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='dkmpc developers',
    maintainer_email='dkmpc@example.org',
    description='The rclpy-free code every dkmpc package shares: settings dataclasses, parameter files, --help, '
                'message <-> numpy conversions, the topic names, the arm geometry.',
    license='Apache-2.0',
    entry_points={'console_scripts': []},
)
