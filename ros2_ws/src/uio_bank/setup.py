from setuptools import find_packages, setup

package_name = 'uio_bank'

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
    description='Unknown input observer synthesis, analysis and the residual bank, with the bank and single-observer nodes.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'uio_bank = uio_bank.nodes.bank:main',
            'uio_observer = uio_bank.nodes.observer:main',
        ],
    },
)
