from setuptools import find_packages, setup

package_name = 'building_sim'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['data/*', 'scenarios/*']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='SIL FDI maintainers',
    maintainer_email='sil-fdi@example.com',
    description='The simulated building: plant, ground motions, fault injection, sensor noise, scenarios, and the simulator node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'simulator = building_sim.nodes.simulator:main',
        ],
    },
)
