"""Build script of the casescan_io ament_python package."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'casescan_io'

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
    description=('I/O module model of the casescan cell: trigger state machine with latched '
                 'faults, watchdog, the io node and a Modbus/TCP backend.'),
    license='Apache-2.0',
    entry_points={'console_scripts': ['io_node = casescan_io.io_node:main']},
)
