"""Build script of the casescan_scanner_sim ament_python package."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'casescan_scanner_sim'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={PACKAGE: ['native/*.c']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
    ] + [('share/' + PACKAGE + '/' + d, glob(d + '/*')) for d in ('config', 'launch', 'urdf')
         if glob(d + '/*')],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=False,
    maintainer='casescan maintainers',
    maintainer_email='maintainers@casescan.dev',
    description=(
        "Simulator of the casescan cell: IRB 6700 robot with closed-form IK, casing, "
        "positioner, optical tracker and an Embree laser scanner, and the scanner_sim "
        "node."),
    license='Apache-2.0',
    entry_points={
        'console_scripts': ['scanner_sim_node = casescan_scanner_sim.scanner_sim_node:main'],
        # the planner's plug-ins (casescan_planner.core.methods)
        'casescan_planner.methods': [
            'optimized = casescan_scanner_sim.core.optimize:OptimizedMethod',
        ],
        'casescan_planner.cell_checks': [
            'simulator = casescan_scanner_sim.core.cell_check:make_cell_check',
        ],
    },
)
