"""The optional compiled part: the batch's time loop (agent/batch_step.c, loaded by agent/batch_kernel.py with
ctypes).  Everything else is in pyproject.toml.  Without a C compiler the install goes on without it and the
batch runs its numpy loop."""

from setuptools import Extension, setup

setup(ext_modules=[Extension("dobdrive.agent._batch_step", ["agent/batch_step.c"], optional=True,
                             extra_compile_args=["-O3", "-ffp-contract=off", "-std=gnu99", "-Wno-psabi"])])
