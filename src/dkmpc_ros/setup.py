from setuptools import find_packages, setup

package_name = 'dkmpc_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', ['config/fastdds.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='dkmpc developers',
    maintainer_email='dkmpc@example.org',
    description='The rclpy glue every dkmpc node uses: settings declared as parameters, QoS by role, the node main, '
                'the process harness.',
    license='Apache-2.0',
    entry_points={'console_scripts': []},
)
