from setuptools import find_packages, setup

package_name = 'lqr_controller'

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
    description='LQR damper controller with a steady-state Kalman filter, and its node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'controller = lqr_controller.nodes.controller:main',
            'control_loop = lqr_controller.nodes.control_loop:main',
        ],
    },
)
