"""Build of the C extension quatanim._kernels (the metadata is in pyproject.toml)."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "quatanim._kernels",
            sources=["quatanim/_kernels.c"],
            # No -ffast-math: the kernels compare against infinity and rely on IEEE rounding
            # (float32 storage is modelled exactly); no contraction into fused multiply-adds:
            # the meshopt filter decode is modelled in float32 operation by operation.
            extra_compile_args=["-O3", "-fno-math-errno", "-ffp-contract=off", "-std=c11"],
        )
    ]
)
