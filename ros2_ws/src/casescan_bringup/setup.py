"""Build script of the casescan_bringup ament_python package."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'casescan_bringup'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
    ] + [('share/' + PACKAGE + '/' + d, glob(d + '/*')) for d in ('config', 'launch', 'urdf')
         if glob(d + '/*')],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='casescan maintainers',
    maintainer_email='maintainers@casescan.dev',
    description=(
        "Bringup of casescan: launch files, configuration, the session runner, the "
        "rosbag2 recorder and the coverage and wall-thickness report."),
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'session = casescan_bringup.session:main',
        'recorder = casescan_bringup.recorder_node:main',
        'report = casescan_bringup.report_cli:main',
        'casescan-report = casescan_bringup.report_cli:main',
    ]},
)
