from setuptools import find_packages, setup

package_name = 'sil_bag'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: []},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='SIL FDI maintainers',
    maintainer_email='sil-fdi@example.com',
    description='rosbag2 (MCAP) recording, reading, recovery and replay of the contract topics.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder = sil_bag.nodes.recorder:main',
            'replay = sil_bag.nodes.replay:main',
            'recover = sil_bag.cli:recover_main',
            'foxglove = sil_bag.nodes.foxglove_bridge:main',
        ],
    },
)
