from setuptools import find_packages, setup

package_name = 'fdi_evaluation'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['campaign/specs/*.yaml', 'campaign/specs/params/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='SIL FDI maintainers',
    maintainer_email='sil-fdi@example.com',
    description='Offline evaluation of the monitor: closed-loop runs, threshold calibration, design report, bag analysis, plots, simulated bags and fault-injection campaigns.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'calibrate = fdi_evaluation.calibrate_command:main',
            'design_report = fdi_evaluation.design_report:main',
            'analyze = fdi_evaluation.cli:analyze_main',
            'plot = fdi_evaluation.cli:plot_main',
            'campaign = fdi_evaluation.campaign.command:main',
        ],
    },
)
