"""The three compiled extensions, built by ``pip install`` (everything else is in pyproject.toml).

- ``pipeline.io._scan``: the record heads of a decompressed MCAP chunk in one pass, plain C on buffers.
- ``pipeline.dynamics._kernels``: the decomposition's small dense kernels, plain C on buffers (no numpy headers).
- ``pipeline.robot._model_pass``: the model's Pinocchio passes over a batch of frames, C++ over pin's headers and
  libraries. Its build requirements (pyproject.toml: libpinocchio, cmeel-eigen, cmeel-boost) put pin's C++ core,
  Eigen's headers and boost.python in the build environment; the extension finds libpinocchio_default and
  boost.python at run time because ``pipeline.robot.passes`` imports ``pinocchio`` (which loads them) first.
"""

from __future__ import annotations

import sys
from pathlib import Path

from setuptools import Extension, setup


def _cmeel_dir(rel: str) -> str:
    """The first ``cmeel.prefix/<rel>`` on ``sys.path`` (the wheels of libpinocchio and cmeel-eigen install there)."""
    for entry in sys.path:
        cand = Path(entry) / "cmeel.prefix" / rel
        if cand.is_dir():
            return str(cand)
    raise SystemExit(f"fbid build: cmeel.prefix/{rel} not found on sys.path; install the build requirements "
                     "(libpinocchio, cmeel-eigen and cmeel-boost: pyproject.toml's [build-system])")


# pin's CMake exports these for code that includes its headers: boost's MPL lists long enough for its joint
# variant, and the declarations of libpinocchio_default's explicit instantiations (so they are linked, not compiled)
_PIN_DEFINES = [("BOOST_MPL_LIMIT_LIST_SIZE", "30"), ("BOOST_MPL_LIMIT_VECTOR_SIZE", "30"),
                ("BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", None), ("BOOST_FUSION_INVOKE_MAX_ARITY", "12"),
                ("PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION", None)]

setup(
    ext_modules=[
        Extension("pipeline.io._scan", sources=["pipeline/io/_scan.c"], extra_compile_args=["-O2", "-std=c11"]),
        Extension("pipeline.dynamics._kernels", sources=["pipeline/dynamics/_kernels.c"],
                  extra_compile_args=["-O3", "-std=c11", "-fopenmp-simd"]),  # simd reductions, no OpenMP runtime
        Extension("pipeline.robot._model_pass", sources=["pipeline/robot/_model_pass.cpp"], language="c++",
                  include_dirs=[_cmeel_dir("include"), _cmeel_dir("include/eigen3")],
                  library_dirs=[_cmeel_dir("lib")],
                  libraries=["pinocchio_default", f"boost_python{sys.version_info[0]}{sys.version_info[1]}"],
                  define_macros=_PIN_DEFINES,
                  # no -march: Eigen's alignment must be the one pin was built with
                  extra_compile_args=["-O2", "-std=c++17", "-Wno-deprecated-declarations"]),
    ],
    options={"build_ext": {"parallel": 2}},  # the C++ one takes ~16 s (pin's headers), the C ones ~3 s together
)
