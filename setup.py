"""Build hook for the optional compiled kernels (the metadata is in pyproject.toml).

``qpik._planar_kernel`` (the per-sample terms of qpik.planar) and ``qpik._qp_kernel`` (the dense
closed forms and residuals of the HQP cascade) are plain C on the CPython API (no numpy headers). Both
are optional: without a C compiler the package installs without them and the same computations run in
Python (qpik/planar.py, qpik/controllers/hqp.py).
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
        for name in ("_planar_kernel", "_qp_kernel")
    ]
)
