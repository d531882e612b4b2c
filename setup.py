"""Build hook for the optional compiled kernels (the metadata is in pyproject.toml).

``qpik._planar_kernel`` (the per-sample terms of qpik.planar), ``qpik._qp_kernel`` (the dense objective, box,
closed forms and residuals of qpik.problem) and ``qpik._distance_kernel`` (segment × sphere/circle distances
of the velocity dampers) are plain C on the CPython API (no numpy headers). All are optional: without a C
compiler the package installs without them and the same computations run in Python and numpy.

The packages are found here rather than listed in pyproject.toml, because ``urdf/`` sits outside ``qpik/``.
"""

from setuptools import Extension, find_packages, setup

setup(
    # every package under qpik/, found (a new one cannot be left out); the shipped URDFs live in the top-level
    # urdf/ folder and install as qpik.urdf
    packages=[*find_packages(include=["qpik", "qpik.*"]), "qpik.urdf"],
    package_dir={"qpik.urdf": "urdf"},
    ext_modules=[
        Extension(
            f"qpik.{name}",
            sources=[f"qpik/{name}.c"],
            depends=["qpik/_kernel_buffers.h"],
            extra_compile_args=["-O2"],
            optional=True,
        )
        for name in ("_planar_kernel", "_qp_kernel", "_distance_kernel")
    ],
)
