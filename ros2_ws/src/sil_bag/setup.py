from glob import glob

from setuptools import find_packages, setup

package_name = 'sil_bag'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['data/*', 'config/*', 'scenarios/*']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob(package_name + '/config/*')),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='SIL FDI maintainers',
    maintainer_email='sil-fdi@example.com',
    description='MCAP recording, bag replay, offline analysis and plots of the SIL fault monitor.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder = sil_bag.nodes.recorder:main',
            'replay = sil_bag.nodes.replay:main',
            'analyze = sil_bag.cli:analyze_main',
            'plot = sil_bag.cli:plot_main',
            'recover = sil_bag.cli:recover_main',
        ],
    },
)
