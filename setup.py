# Copyright 2026 The dob_servo Authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""Install script of the dob_servo ament_python package."""

from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'dob_servo'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'),
         glob('config/*.yaml') + glob('config/*.xml')),
        (os.path.join('share', package_name, 'config', 'experiments'),
         glob('config/experiments/*.yaml')),
        (os.path.join('share', package_name, 'config', 'controllers'),
         glob('config/controllers/*.yaml')),
        (os.path.join('share', package_name, 'config', 'foxglove'),
         glob('config/foxglove/*.json')),
        (os.path.join('share', package_name, 'config', 'plotjuggler'),
         glob('config/plotjuggler/*.xml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='dob_servo developers',
    maintainer_email='dob-servo@example.com',
    description='PID + disturbance observer position servo for ROS 2 Jazzy.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'plant = dob_servo.nodes.plant:main',
            'controller = dob_servo.nodes.controller:main',
            'disturbance = dob_servo.nodes.disturbance:main',
            'reference = dob_servo.nodes.reference:main',
            'servo = dob_servo.nodes.servo:main',
            'recorder = dob_servo.nodes.recorder:main',
            'player = dob_servo.nodes.player:main',
            'report = dob_servo.report.cli:main',
            'dob-servo = dob_servo.cli:main',
        ],
    },
)
