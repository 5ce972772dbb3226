"""Build hook for the compiled C core; all project metadata lives in pyproject.toml."""

from setuptools import setup

setup(cffi_modules=["src/flatrack/_cffi_build.py:ffibuilder"])
