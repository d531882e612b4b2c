"""Build hook for the optional compiled kernels (the metadata is in pyproject.toml).

``qpik._planar_kernel`` (the per-sample terms of qpik.planar), ``qpik._qp_kernel`` (the dense objective, box,
closed forms and residuals of qpik.problem) and ``qpik._distance_kernel`` (segment × sphere/circle distances
of the velocity dampers) are plain C on the CPython API (no numpy headers). All are optional: without a C
compiler the package installs without them and the same computations run in Python and numpy.
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            f"qpik.{name}",
            sources=[f"qpik/{name}.c"],
            depends=["qpik/_kernel_buffers.h"],
            extra_compile_args=["-O2"],
            optional=True,
        )
        for name in ("_planar_kernel", "_qp_kernel", "_distance_kernel")
    ]
)
