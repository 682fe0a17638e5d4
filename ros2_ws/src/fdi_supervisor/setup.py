from glob import glob

from setuptools import find_packages, setup

package_name = 'fdi_supervisor'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: []},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='SIL FDI maintainers',
    maintainer_email='sil-fdi@example.com',
    description='Residual evaluation, adaptive thresholds and structure-matrix isolation, with the supervisor node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'supervisor = fdi_supervisor.nodes.supervisor:main',
            'monitor = fdi_supervisor.nodes.monitor:main',
        ],
    },
)
