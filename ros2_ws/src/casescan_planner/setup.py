"""Build script of the casescan_planner ament_python package."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'casescan_planner'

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
        "Scan-path planner of casescan: the paper's annular ring model of conical "
        "casings, overlap compensation, inner rings, robot program export, and the "
        "planner node."),
    license='Apache-2.0',
    entry_points={
        'console_scripts': ['planner_node = casescan_planner.planner_node:main',
                            'casescan-plan = casescan_planner.plan_cli:main'],
        # planning methods (casescan_planner.core.methods): name = method name
        'casescan_planner.methods': [
            'paper = casescan_planner.core.ring_methods:PaperMethod',
            'model = casescan_planner.core.ring_methods:ModelMethod',
        ],
    },
)
