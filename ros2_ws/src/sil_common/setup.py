from glob import glob

from setuptools import find_packages, setup

package_name = 'sil_common'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['config/*', 'data/*']},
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
    description='What the SIL graph shares: the parameter file and its loader, the nominal building model, the interface contract (topics, status names, message builders), the CDR codec, the stamp pairer and node start-up helpers.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
        ],
    },
)
