from glob import glob

from setuptools import find_packages, setup

package_name = 'dkmpc_model'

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
    description='Deep Koopman and RBF Koopman models of the arm: data collection, training from bags, scoring, the encoder service.',
    license='Apache-2.0',
    entry_points={
        # Executables are registered here by the issue that delivers them (never as stubs).
        'console_scripts': [
            'excite = dkmpc_model.excite_node:main',
            'record = dkmpc_model.record_cli:main',
            'play = dkmpc_model.play_cli:main',
            'collect_sim = dkmpc_model.collect_sim_cli:main',
            'train = dkmpc_model.train_cli:main',
            'score = dkmpc_model.score_cli:main',
            'encoder = dkmpc_model.encoder_node:main',
        ],
    },
)
