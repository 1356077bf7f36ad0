"""Build script of the casescan_common ament_python package."""
from setuptools import find_packages, setup

PACKAGE = 'casescan_common'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='casescan maintainers',
    maintainer_email='maintainers@casescan.dev',
    description=('Plumbing shared by the casescan packages: node main loop, parameter '
                 'tables, node processes and the pytest fixtures of the packages\' tests.'),
    license='Apache-2.0',
)
