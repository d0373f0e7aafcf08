"""setuptools shim: colcon's ament_python build calls setup.py; metadata is in setup.cfg."""

from setuptools import setup

setup()
