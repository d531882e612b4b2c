"""Build hook for the optional compiled kernel of qpik.planar (the metadata is in pyproject.toml).

``qpik._planar_kernel`` is plain C on the CPython API (no numpy headers). It is optional: without a C
compiler the package installs without it and qpik.planar computes the same terms in Python.
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "qpik._planar_kernel",
            sources=["qpik/_planar_kernel.c"],
            extra_compile_args=["-O2"],
            optional=True,
        )
    ]
)
